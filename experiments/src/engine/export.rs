//! A trained model on disk without its optimizer state: sparse (pruned weights take no
//! space, `prune::save_sparse`) or dense, with the NeRF config as metadata, and loading the
//! sparse form back for the inference engine.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use nerf::{Field, Model, NerfConfig, Param, ParamStore};
use prune::TensorRef;

/// The `format` metadata of an exported model.
pub const FORMAT: &str = "cfp-nerf-model/1";

fn views<'a>(model: &'a Model, names: &'a [String]) -> Result<Vec<TensorRef<'a>>> {
    let mut out = Vec::new();
    let mut k = 0;
    for field in [&model.coarse, &model.fine] {
        for p in &field.params.params {
            out.push(TensorRef::new(&names[k], &p.shape, &p.data)?);
            k += 1;
        }
    }
    Ok(out)
}

fn names(model: &Model) -> Vec<String> {
    [("coarse", &model.coarse), ("fine", &model.fine)]
        .iter()
        .flat_map(|(net, f)| f.params.params.iter().map(move |p| format!("{net}.{}", p.name)))
        .collect()
}

fn metadata(config: &NerfConfig) -> HashMap<String, String> {
    HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("config".to_string(), serde_json::to_string(config).expect("serialises")),
    ])
}

/// Writes `model` sparse: each weight matrix as CSR where that is smaller. Returns the bytes
/// written.
pub fn save_sparse(model: &Model, config: &NerfConfig, path: &Path) -> Result<u64> {
    let n = names(model);
    prune::save_sparse(path, &views(model, &n)?, &metadata(config))?;
    Ok(std::fs::metadata(path)?.len())
}

/// Writes `model` dense (every weight as F32, zeros included), as a dense checkpoint stores
/// it less its optimizer state. Returns the bytes written.
pub fn save_dense(model: &Model, path: &Path) -> Result<u64> {
    let n = names(model);
    let owned: Vec<prune::NamedTensor> = views(model, &n)?
        .iter()
        .map(|t| prune::NamedTensor::new(t.name(), t.shape().to_vec(), t.data().to_vec()))
        .collect::<std::result::Result<_, _>>()?;
    prune::save_tensors(path, &owned)?;
    Ok(std::fs::metadata(path)?.len())
}

/// Loads a model written by [`save_sparse`], checking every tensor against the architecture
/// its config names.
///
/// # Errors
/// Not such a file, or a tensor missing or of the wrong shape for the config.
pub fn load_sparse(path: &Path) -> Result<(NerfConfig, Model)> {
    let (tensors, meta) = prune::load_sparse(path)?;
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        bail!(
            "{} is not an exported model (no '{FORMAT}' format metadata)",
            path.display()
        );
    }
    let config: NerfConfig = serde_json::from_str(
        meta.get("config")
            .with_context(|| format!("{} has no config metadata", path.display()))?,
    )
    .with_context(|| format!("malformed config metadata in {}", path.display()))?;
    config.field.validate()?;
    let mut by_name: HashMap<String, prune::NamedTensor> = tensors.into_iter().map(|t| (t.name.clone(), t)).collect();
    let mut field = |net: &str| -> Result<Field> {
        let mut store = ParamStore::default();
        for (name, shape) in config.field.layout() {
            let key = format!("{net}.{name}");
            let t = by_name.remove(&key).with_context(|| {
                format!(
                    "{} is of another architecture: no tensor '{key}' for {}",
                    path.display(),
                    config.field.describe()
                )
            })?;
            if t.shape != shape {
                bail!(
                    "{} is of another architecture: '{key}' is {:?}, expected {shape:?} for {}",
                    path.display(),
                    t.shape,
                    config.field.describe()
                );
            }
            store.params.push(Param {
                name,
                shape,
                data: t.data,
            });
        }
        Ok(Field {
            config: config.field,
            params: store,
        })
    };
    let model = Model {
        coarse: field("coarse")?,
        fine: field("fine")?,
    };
    Ok((config, model))
}
