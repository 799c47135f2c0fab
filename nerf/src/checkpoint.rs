//! Checkpoints: both fields, Adam's moments and the step, in one safetensors file with the
//! exact config as metadata. Written atomically (temp file + rename).

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::adam::AdamState;
use crate::config::NerfConfig;
use crate::error::{io_err, NerfError, Result};
use crate::field::Field;
use crate::model::Model;
use crate::params::{Param, ParamStore};

const FORMAT: &str = "cfp-nerf/1";

/// What a checkpoint holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub config: NerfConfig,
    pub model: Model,
    /// Adam state of the coarse and the fine field.
    pub adam: [AdamState; 2],
    /// Steps completed.
    pub step: usize,
}

fn to_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// safetensors writes its metadata map in hash order, so two saves of one model differed in
/// their header bytes. This rewrites the header JSON with its keys sorted (the same length:
/// the same compact JSON in another order), so equal checkpoints are equal files.
fn sorted_header(mut buf: Vec<u8>) -> Vec<u8> {
    let n = u64::from_le_bytes(buf[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&buf[8..8 + n]).expect("safetensors wrote JSON");
    let mut sorted = serde_json::to_vec(&header).expect("JSON serialises");
    if sorted.len() <= n {
        sorted.resize(n, b' ');
        buf[8..8 + n].copy_from_slice(&sorted);
    }
    buf
}

/// Writes `bytes` to `path` atomically: a sibling temp file, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    // A uniquely named temporary file in the same folder (so the rename is atomic and two
    // writers of one path never share it), removed on any failure when it drops.
    let write_err = |source| NerfError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(write_err)?;
    tmp.as_file_mut().write_all(bytes).map_err(write_err)?;
    tmp.as_file().sync_all().map_err(write_err)?;
    tmp.persist(path).map_err(|e| write_err(e.error))?;
    // The rename itself made durable: sync the folder (where the platform allows opening one).
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

impl Checkpoint {
    /// Saves to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (k, (net, f)) in self.model.fields().iter().enumerate() {
            for (i, p) in f.params.params.iter().enumerate() {
                named.push((format!("{net}.{}", p.name), p.shape.clone(), to_bytes(&p.data)));
                named.push((
                    format!("adam.m.{net}.{}", p.name),
                    p.shape.clone(),
                    to_bytes(&self.adam[k].m[i]),
                ));
                named.push((
                    format!("adam.v.{net}.{}", p.name),
                    p.shape.clone(),
                    to_bytes(&self.adam[k].v[i]),
                ));
            }
        }
        let views: Vec<(String, TensorView)> = named
            .iter()
            .map(|(n, s, b)| {
                (
                    n.clone(),
                    TensorView::new(Dtype::F32, s.clone(), b).expect("shape matches data"),
                )
            })
            .collect();
        let meta: HashMap<String, String> = [
            ("format".to_string(), FORMAT.to_string()),
            (
                "config".to_string(),
                serde_json::to_string(&self.config).expect("config serialises"),
            ),
            ("step".to_string(), self.step.to_string()),
            ("adam_t".to_string(), format!("{},{}", self.adam[0].t, self.adam[1].t)),
        ]
        .into_iter()
        .collect();
        let bytes = safetensors::tensor::serialize(views, &Some(meta)).map_err(|e| NerfError::Checkpoint {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        write_atomic(path, &sorted_header(bytes))
    }

    /// Loads a checkpoint, checking every tensor against the architecture its config names.
    ///
    /// # Errors
    /// An unreadable or non-safetensors file, missing metadata, or a tensor missing or of the
    /// wrong shape for the config ([`NerfError::Architecture`]).
    pub fn load(path: &Path) -> Result<Self> {
        let ck = |msg: String| NerfError::Checkpoint {
            path: path.to_path_buf(),
            msg,
        };
        if !path.is_file() {
            return Err(ck("file not found".into()));
        }
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(|e| ck(format!("not a safetensors file ({e})")))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(ck(format!("not a {FORMAT} checkpoint (no or other 'format' metadata)")));
        }
        let config: NerfConfig =
            serde_json::from_str(meta.get("config").ok_or_else(|| ck("no config metadata".into()))?)
                .map_err(|e| ck(format!("malformed config metadata: {e}")))?;
        let step: usize = meta
            .get("step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| ck("no step metadata".into()))?;
        let ts: Vec<u64> = meta
            .get("adam_t")
            .map(|s| s.split(',').filter_map(|x| x.parse().ok()).collect())
            .unwrap_or_default();
        let st = SafeTensors::deserialize(&bytes).map_err(|e| ck(e.to_string()))?;
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>> {
            let t = st.tensor(name).map_err(|_| NerfError::Architecture {
                path: path.to_path_buf(),
                found: format!("no tensor '{name}'"),
                expected: format!("{} ({})", name, config.field.describe()),
            })?;
            if t.shape() != shape || t.dtype() != Dtype::F32 {
                return Err(NerfError::Architecture {
                    path: path.to_path_buf(),
                    found: format!("'{name}' of shape {:?} {:?}", t.shape(), t.dtype()),
                    expected: format!("shape {shape:?} F32 for {}", config.field.describe()),
                });
            }
            Ok(t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        config.field.validate()?;
        let layout = config.field.layout();
        let mut fields = Vec::new();
        let mut adam = Vec::new();
        for (k, net) in ["coarse", "fine"].iter().enumerate() {
            let mut store = ParamStore::default();
            let mut st_ = AdamState {
                t: ts.get(k).copied().unwrap_or(0),
                ..Default::default()
            };
            for (name, shape) in &layout {
                store.params.push(Param {
                    name: name.clone(),
                    shape: shape.clone(),
                    data: read(&format!("{net}.{name}"), shape)?,
                });
                st_.m.push(read(&format!("adam.m.{net}.{name}"), shape)?);
                st_.v.push(read(&format!("adam.v.{net}.{name}"), shape)?);
            }
            fields.push(Field {
                config: config.field,
                params: store,
            });
            adam.push(st_);
        }
        let fine = fields.pop().expect("two fields");
        let coarse = fields.pop().expect("two fields");
        let a1 = adam.pop().expect("two states");
        let a0 = adam.pop().expect("two states");
        Ok(Self {
            config,
            model: Model { coarse, fine },
            adam: [a0, a1],
            step,
        })
    }
}
