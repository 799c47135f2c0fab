//! Checkpoints: both fields, Adam's moments and the step, in one safetensors file with the
//! exact config as metadata. Written atomically (temp file + rename).

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::config::NerfConfig;
use crate::error::{io_err, NerfError, Result};
use crate::field::params::{Param, ParamStore};
use crate::field::Field;
use crate::model::Model;
use crate::train::adam::AdamState;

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

pub use crate::atomic::write_atomic;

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
    /// An unreadable or non-safetensors file, metadata (`format`, `config`, `step`, `adam_t`)
    /// missing or malformed ([`NerfError::Checkpoint`], naming the file and the field), or a
    /// tensor missing or of the wrong shape for the config ([`NerfError::Architecture`]).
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
        let field = |key: &str, what: &str| {
            meta.get(key)
                .map(String::as_str)
                .ok_or_else(|| ck(format!("no '{key}' metadata ({what})")))
        };
        let config: NerfConfig = serde_json::from_str(field("config", "the run's config")?)
            .map_err(|e| ck(format!("malformed 'config' metadata: {e}")))?;
        let step_s = field("step", "the steps completed")?;
        let step: usize = step_s
            .parse()
            .map_err(|_| ck(format!("malformed 'step' metadata '{step_s}': expected a step count")))?;
        // Adam's step counts set its bias correction: a default of 0 would resume with the
        // wrong update, so a missing or garbled value is an error, not step 0.
        let ts_s = field("adam_t", "Adam's step counts of the coarse and fine fields")?;
        let ts: Vec<u64> = match ts_s
            .split(',')
            .map(str::parse)
            .collect::<std::result::Result<Vec<u64>, _>>()
        {
            Ok(ts) if ts.len() == 2 => ts,
            _ => {
                return Err(ck(format!(
                    "malformed 'adam_t' metadata '{ts_s}': expected two step counts 'coarse,fine'"
                )))
            }
        };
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
            let v: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            // A run that diverged is never saved: a non-finite value is damage.
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(ck(format!("tensor '{name}' has a non-finite value at {i}")));
            }
            Ok(v)
        };
        config.field.validate()?;
        let layout = config.field.layout();
        let mut fields = Vec::new();
        let mut adam = Vec::new();
        for (k, net) in ["coarse", "fine"].iter().enumerate() {
            let mut store = ParamStore::default();
            let mut st_ = AdamState {
                t: ts[k],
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::field::FieldConfig;
    use std::path::PathBuf;

    /// A small checkpoint (untrained 2 x 8 fields, Adam at step 3) saved in `dir`.
    fn saved(dir: &Path) -> (Checkpoint, PathBuf) {
        let mut config = Preset::Smoke.config();
        config.field = FieldConfig::sized(2, 8);
        let model = Model::new(config.field, 0).unwrap();
        let adam = [&model.coarse, &model.fine].map(|f| AdamState {
            t: 3,
            ..AdamState::new(&f.params)
        });
        let ck = Checkpoint {
            config,
            model,
            adam,
            step: 3,
        };
        let p = dir.join("ck.safetensors");
        ck.save(&p).unwrap();
        (ck, p)
    }

    /// Rewrites `path` with its tensors and `edit` applied to its metadata.
    fn edit_metadata(path: &Path, edit: impl FnOnce(&mut HashMap<String, String>)) {
        let bytes = std::fs::read(path).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut meta = header.metadata().clone().unwrap();
        edit(&mut meta);
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let out = safetensors::tensor::serialize(st.tensors(), &Some(meta)).unwrap();
        std::fs::write(path, out).unwrap();
    }

    /// A checkpoint holding a non-finite weight is refused, naming the tensor.
    #[test]
    fn a_non_finite_weight_is_damage() {
        let dir = tempfile::tempdir().unwrap();
        let (mut ck, p) = saved(dir.path());
        ck.model.fine.params.params[0].data[1] = f32::NAN;
        ck.save(&p).unwrap();
        let e = Checkpoint::load(&p).unwrap_err().to_string();
        let name = &ck.model.fine.params.params[0].name;
        assert!(
            e.contains(&format!("tensor 'fine.{name}' has a non-finite value at 1")),
            "{e}"
        );
    }

    /// Every metadata field a resume depends on is required: missing or garbled, the load
    /// fails naming the file and the field (checked to fail: with the old
    /// `unwrap_or_default` / `unwrap_or(0)` for `adam_t`, the file loaded with Adam at step
    /// 0 and the missing and garbled `adam_t` cases returned Ok).
    #[test]
    fn missing_or_garbled_metadata_is_an_error_naming_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let (ck, p) = saved(dir.path());
        assert_eq!(Checkpoint::load(&p).unwrap(), ck);
        edit_metadata(&p, |_| {});
        assert_eq!(Checkpoint::load(&p).unwrap(), ck, "rewriting keeps a valid file");
        let cases: [(&str, Option<&str>, &str); 8] = [
            ("adam_t", None, "no 'adam_t' metadata"),
            ("adam_t", Some(""), "malformed 'adam_t' metadata ''"),
            ("adam_t", Some("3"), "malformed 'adam_t' metadata '3'"),
            ("adam_t", Some("3,x"), "malformed 'adam_t' metadata '3,x'"),
            ("adam_t", Some("3,3,3"), "malformed 'adam_t' metadata '3,3,3'"),
            ("step", None, "no 'step' metadata"),
            ("step", Some("-1"), "malformed 'step' metadata '-1'"),
            ("config", Some("{"), "malformed 'config' metadata"),
        ];
        for (key, value, want) in cases {
            let (_, p) = saved(dir.path());
            edit_metadata(&p, |m| match value {
                None => {
                    m.remove(key);
                }
                Some(v) => {
                    m.insert(key.into(), v.into());
                }
            });
            // On failure, shows what a silent default loaded: (step, Adam's t coarse, fine).
            let e = Checkpoint::load(&p)
                .map(|c| (c.step, c.adam[0].t, c.adam[1].t))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(want) && e.contains(&p.display().to_string()),
                "{key} = {value:?}: {e}"
            );
        }
    }
}
