//! Masks and baked weights on disk, as safetensors.
//!
//! A mask file holds one `U8` tensor per mask, named `mask.<tensor name>`, with the
//! tensor's shape and values 1 (kept) or 0 (pruned), so it can sit beside a checkpoint.
//! Baking turns masked weights into plain ones (pruned entries exactly 0.0) for export.
//! Every write goes to a temporary file in the same directory and is renamed over the
//! target, so a crash never leaves a half-written file.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use crate::error::PruneError;
use crate::mask::{apply_keep, Mask, MaskSet};
use crate::tensor::{NamedTensor, TensorRef};

/// Prefix of every tensor name in a mask file.
pub const MASK_PREFIX: &str = "mask.";

fn st_error(path: &Path, e: impl std::fmt::Display) -> PruneError {
    PruneError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> PruneError + '_ {
    move |source| PruneError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// `safetensors::serialize` with the header's keys sorted: safetensors writes its metadata
/// map in hash order, so two saves of the same tensors differed in their header bytes. The
/// sorted header is the same compact JSON in another order, so it has the same length.
///
/// A file of no tensors is written here: safetensors 0.3 writes its header as `{},"__metadata__":…}`,
/// which is not JSON.
pub(crate) fn serialize_sorted<S, V, I>(
    views: I,
    meta: &Option<HashMap<String, String>>,
) -> Result<Vec<u8>, safetensors::SafeTensorError>
where
    S: AsRef<str> + Ord + std::fmt::Display,
    V: safetensors::View,
    I: IntoIterator<Item = (S, V)>,
{
    let views: Vec<(S, V)> = views.into_iter().collect();
    if views.is_empty() {
        return Ok(empty_file(meta));
    }
    let mut buf = safetensors::serialize(views, meta)?;
    let n = u64::from_le_bytes(buf[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&buf[8..8 + n]).expect("safetensors wrote JSON");
    let mut sorted = serde_json::to_vec(&header).expect("JSON serialises");
    if sorted.len() <= n {
        sorted.resize(n, b' ');
        buf[8..8 + n].copy_from_slice(&sorted);
    }
    Ok(buf)
}

/// A temporary file beside the target, created with the mode `File::create` gives (0666 less
/// the umask) rather than tempfile's private 0600, so results others should read stay
/// readable once renamed.
fn sibling_temp(dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let mut b = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(0o666));
    }
    b.tempfile_in(dir)
}

/// Writes `bytes` to `path` atomically: a sibling temp file, fsync, rename. (atomic-write-file
/// was tried here and refused: it leaves its temporary file when the rename fails; see
/// `docs/crates-tried-2026-12-18.md`.) Creates the parent folder when missing.
///
/// # Errors
/// [`PruneError::Io`] naming the folder or file that could not be created, written or
/// renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PruneError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    fs::create_dir_all(dir).map_err(io_error(dir))?;
    // A uniquely named temporary file in the same folder, removed on any failure when it drops.
    let mut tmp = sibling_temp(dir).map_err(io_error(dir))?;
    tmp.as_file_mut().write_all(bytes).map_err(io_error(path))?;
    tmp.as_file().sync_all().map_err(io_error(path))?;
    tmp.persist(path).map_err(|e| io_error(path)(e.error))?;
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

fn read(path: &Path) -> Result<Vec<u8>, PruneError> {
    fs::read(path).map_err(io_error(path))
}

/// Saves `masks` to `path` (see the module docs for the layout).
///
/// # Errors
/// [`PruneError::Safetensors`] if serialisation fails, [`PruneError::Io`] if writing does.
pub fn save_masks(path: &Path, masks: &MaskSet) -> Result<(), PruneError> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = masks
        .iter()
        .map(|(name, m)| {
            let data = m.keep().iter().map(|&k| u8::from(k)).collect();
            (format!("{MASK_PREFIX}{name}"), data, m.shape().to_vec())
        })
        .collect();
    let mut views = Vec::with_capacity(bytes.len());
    for (name, data, shape) in &bytes {
        views.push((
            name.as_str(),
            TensorView::new(Dtype::U8, shape.clone(), data).map_err(|e| st_error(path, e))?,
        ));
    }
    let meta = HashMap::from([("format".to_string(), "prune.mask".to_string())]);
    let buf = serialize_sorted(views, &Some(meta)).map_err(|e| st_error(path, e))?;
    write_atomic(path, &buf)
}

/// Loads a mask set saved by [`save_masks`].
///
/// # Errors
/// [`PruneError::Io`] if the file cannot be read; [`PruneError::Safetensors`] if it is
/// not safetensors; [`PruneError::BadMaskFile`] for a tensor not named `mask.<name>`,
/// not `U8`, or holding a value other than 0 and 1.
pub fn load_masks(path: &Path) -> Result<MaskSet, PruneError> {
    let buf = read(path)?;
    let st = SafeTensors::deserialize(&buf).map_err(|e| st_error(path, e))?;
    let bad = |tensor: &str, reason: String| PruneError::BadMaskFile {
        path: path.to_path_buf(),
        tensor: tensor.to_string(),
        reason,
    };
    let mut masks = MaskSet::new();
    for (stored, view) in st.tensors() {
        let name = stored
            .strip_prefix(MASK_PREFIX)
            .ok_or_else(|| bad(&stored, format!("name does not start with `{MASK_PREFIX}`")))?;
        if view.dtype() != Dtype::U8 {
            return Err(bad(&stored, format!("dtype {:?}, expected U8", view.dtype())));
        }
        let mut keep = Vec::with_capacity(view.data().len());
        for (i, &b) in view.data().iter().enumerate() {
            match b {
                0 => keep.push(false),
                1 => keep.push(true),
                v => return Err(bad(&stored, format!("value {v} at index {i} is not 0 or 1"))),
            }
        }
        masks.insert(name, Mask::from_keep(name, view.shape().to_vec(), keep)?);
    }
    Ok(masks)
}

/// Plain copies of `tensors` with every masked-out entry set to 0.0.
///
/// Tensors without a mask are copied unchanged; a baked model computes exactly what the
/// masked one does.
///
/// # Errors
/// As [`MaskSet::apply`]: every mask must find its tensor, with its shape.
pub fn bake(tensors: &[TensorRef<'_>], masks: &MaskSet) -> Result<Vec<NamedTensor>, PruneError> {
    masks.check_against(tensors)?;
    tensors
        .iter()
        .map(|t| {
            let mut data = t.data().to_vec();
            if let Some(m) = masks.get(t.name()) {
                apply_keep(m.keep(), &mut data);
            }
            NamedTensor::new(t.name(), t.shape().to_vec(), data)
        })
        .collect()
}

/// Saves `tensors` as `F32` (little-endian) safetensors under their own names.
///
/// # Errors
/// [`PruneError::Safetensors`] if serialisation fails (e.g. a repeated name),
/// [`PruneError::Io`] if writing does.
pub fn save_tensors(path: &Path, tensors: &[NamedTensor]) -> Result<(), PruneError> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|t| t.data.iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    let mut views = Vec::with_capacity(tensors.len());
    for (t, data) in tensors.iter().zip(&bytes) {
        if views.iter().any(|(n, _)| *n == t.name.as_str()) {
            return Err(PruneError::DuplicateTensor { name: t.name.clone() });
        }
        views.push((
            t.name.as_str(),
            TensorView::new(Dtype::F32, t.shape.clone(), data).map_err(|e| st_error(path, e))?,
        ));
    }
    let buf = serialize_sorted(views, &None).map_err(|e| st_error(path, e))?;
    write_atomic(path, &buf)
}

/// Loads `F32` tensors saved by [`save_tensors`], in name order.
///
/// # Errors
/// [`PruneError::Io`], [`PruneError::Safetensors`]; the latter also for a tensor whose
/// dtype is not `F32`.
pub fn load_tensors(path: &Path) -> Result<Vec<NamedTensor>, PruneError> {
    let buf = read(path)?;
    let st = SafeTensors::deserialize(&buf).map_err(|e| st_error(path, e))?;
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(st_error(
                path,
                format!("tensor `{name}` has dtype {:?}, expected F32", view.dtype()),
            ));
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.push(NamedTensor::new(name, view.shape().to_vec(), data)?);
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

/// A safetensors file holding no tensor, only `meta`: the header (padded with spaces to a
/// multiple of 8 bytes, as safetensors pads) and its length.
fn empty_file(meta: &Option<HashMap<String, String>>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    if let Some(m) = meta {
        let sorted: std::collections::BTreeMap<&String, &String> = m.iter().collect();
        header.insert("__metadata__".into(), serde_json::json!(sorted));
    }
    let mut h = serde_json::to_vec(&header).expect("JSON serialises");
    h.resize(h.len().div_ceil(8) * 8, b' ');
    let mut buf = (h.len() as u64).to_le_bytes().to_vec();
    buf.extend_from_slice(&h);
    buf
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_mask_set_round_trips() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.safetensors");
        save_masks(&p, &MaskSet::new()).unwrap();
        assert!(load_masks(&p).unwrap().is_empty());
    }
}
