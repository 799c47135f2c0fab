//! Pruned tensors on disk in a form that shrinks with sparsity (safetensors).
//!
//! Each 2-D tensor is stored as CSR where that is smaller than dense: `<name>.indptr`
//! (`U32`, rows + 1), `<name>.indices` (`U16` column indices when the matrix has at most
//! 65536 columns, else `U32`) and `<name>.values` (`F32`), with its shape in the metadata key
//! `csr.<name>` as `rows,cols`. Everything else, and any matrix too dense for CSR to pay
//! (about two thirds dense with `U16` indices), is stored dense as `F32` under its own name.
//! A dense checkpoint's zeros cost as much as any weight; this file's do not.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use crate::error::PruneError;
use crate::sparse::Csr;
use crate::tensor::{NamedTensor, TensorRef};

const CSR_KEY: &str = "csr.";

fn st_error(path: &Path, e: impl std::fmt::Display) -> PruneError {
    PruneError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Bytes a (rows, cols) matrix with `nnz` nonzeros takes as CSR.
pub fn csr_bytes(rows: usize, cols: usize, nnz: usize) -> usize {
    let index = if cols <= 1 << 16 { 2 } else { 4 };
    4 * (rows + 1) + (index + 4) * nnz
}

enum Stored {
    Dense(Vec<u8>),
    Csr {
        indptr: Vec<u8>,
        indices: Vec<u8>,
        values: Vec<u8>,
        wide: bool,
    },
}

fn le_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Saves `tensors` (with `metadata`) so that pruned matrices take space by their nonzeros.
///
/// # Errors
/// A repeated name, a metadata key starting with `csr.`, or a failed write.
pub fn save_sparse(
    path: &Path,
    tensors: &[TensorRef<'_>],
    metadata: &HashMap<String, String>,
) -> Result<(), PruneError> {
    let mut meta = metadata.clone();
    if let Some(k) = meta.keys().find(|k| k.starts_with(CSR_KEY)) {
        return Err(st_error(path, format!("metadata key `{k}` is reserved")));
    }
    let mut stored = Vec::with_capacity(tensors.len());
    for t in tensors {
        if stored.iter().any(|(n, _, _)| n == t.name()) {
            return Err(PruneError::DuplicateTensor { name: t.name().into() });
        }
        let s = match *t.shape() {
            [rows, cols] => {
                let csr = Csr::from_dense(rows, cols, t.data());
                if csr_bytes(rows, cols, csr.nnz()) < 4 * rows * cols {
                    meta.insert(format!("{CSR_KEY}{}", t.name()), format!("{rows},{cols}"));
                    let wide = cols > 1 << 16;
                    let indices = if wide {
                        csr.indices().iter().flat_map(|i| i.to_le_bytes()).collect()
                    } else {
                        csr.indices().iter().flat_map(|&i| (i as u16).to_le_bytes()).collect()
                    };
                    Stored::Csr {
                        indptr: csr.indptr().iter().flat_map(|i| i.to_le_bytes()).collect(),
                        indices,
                        values: le_f32(csr.values()),
                        wide,
                    }
                } else {
                    Stored::Dense(le_f32(t.data()))
                }
            }
            _ => Stored::Dense(le_f32(t.data())),
        };
        stored.push((t.name().to_string(), t.shape().to_vec(), s));
    }
    let mut names = Vec::new();
    for (name, shape, s) in &stored {
        match s {
            Stored::Dense(b) => names.push((name.clone(), Dtype::F32, shape.clone(), b)),
            Stored::Csr {
                indptr,
                indices,
                values,
                wide,
            } => {
                names.push((format!("{name}.indptr"), Dtype::U32, vec![indptr.len() / 4], indptr));
                let (dt, w) = if *wide { (Dtype::U32, 4) } else { (Dtype::U16, 2) };
                names.push((format!("{name}.indices"), dt, vec![indices.len() / w], indices));
                names.push((format!("{name}.values"), Dtype::F32, vec![values.len() / 4], values));
            }
        }
    }
    let mut views = Vec::with_capacity(names.len());
    for (n, dt, shape, b) in &names {
        views.push((
            n.as_str(),
            TensorView::new(*dt, shape.clone(), b).map_err(|e| st_error(path, e))?,
        ));
    }
    let buf = crate::serialize::serialize_sorted(views, &Some(meta)).map_err(|e| st_error(path, e))?;
    crate::serialize::write_atomic(path, &buf)
}

fn read_u(view: &TensorView<'_>, path: &Path, name: &str) -> Result<Vec<u32>, PruneError> {
    match view.dtype() {
        Dtype::U16 => Ok(view
            .data()
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]) as u32)
            .collect()),
        Dtype::U32 => Ok(view
            .data()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()),
        d => Err(st_error(path, format!("`{name}` has dtype {d:?}, expected U16 or U32"))),
    }
}

fn read_f32(view: &TensorView<'_>, path: &Path, name: &str) -> Result<Vec<f32>, PruneError> {
    if view.dtype() != Dtype::F32 {
        return Err(st_error(
            path,
            format!("`{name}` has dtype {:?}, expected F32", view.dtype()),
        ));
    }
    Ok(view
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Loads a file written by [`save_sparse`]: every tensor dense again (pruned entries 0.0),
/// in name order, and the caller's metadata.
///
/// # Errors
/// An unreadable file, a missing part of a CSR tensor, or indices that do not fit its shape.
pub fn load_sparse(path: &Path) -> Result<(Vec<NamedTensor>, HashMap<String, String>), PruneError> {
    let buf = std::fs::read(path).map_err(|source| PruneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let (_, header) = SafeTensors::read_metadata(&buf).map_err(|e| st_error(path, e))?;
    let mut meta = header.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(&buf).map_err(|e| st_error(path, e))?;
    let csr: Vec<(String, String)> = meta
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(CSR_KEY).map(|n| (n.to_string(), v.clone())))
        .collect();
    let mut out = Vec::new();
    let mut parts = std::collections::HashSet::new();
    for (name, dims) in &csr {
        let (rows, cols) = dims
            .split_once(',')
            .and_then(|(r, c)| Some((r.parse::<usize>().ok()?, c.parse::<usize>().ok()?)))
            .ok_or_else(|| st_error(path, format!("malformed shape `{dims}` of `{name}`")))?;
        let mut part = |p: &str| {
            let n = format!("{name}.{p}");
            let v = st.tensor(&n).map_err(|_| st_error(path, format!("missing `{n}`")));
            parts.insert(n);
            v
        };
        let (ip, ix, vs) = (part("indptr")?, part("indices")?, part("values")?);
        // 16-bit indices are written only for matrices at most 2^16 wide: a wider shape with
        // them is a damaged header (and would size a dense matrix the file cannot describe).
        if ix.dtype() == Dtype::U16 && cols > 1 << 16 {
            return Err(st_error(
                path,
                format!("shape {rows}x{cols} of `{name}` is wider than its 16-bit indices address"),
            ));
        }
        let indptr = read_u(&ip, path, name)?;
        let indices = read_u(&ix, path, name)?;
        let values = read_f32(&vs, path, name)?;
        let dense = Csr::new(rows, cols, indptr, indices, values)
            .map_err(|e| {
                st_error(
                    path,
                    format!("CSR parts of `{name}` do not fit its shape {rows}x{cols}: {e}"),
                )
            })?
            .try_to_dense()
            .map_err(|e| st_error(path, format!("`{name}`: {e}")))?;
        out.push(NamedTensor::new(name.clone(), vec![rows, cols], dense)?);
    }
    for (name, view) in st.tensors() {
        if !parts.contains(&name) {
            let data = read_f32(&view, path, &name)?;
            out.push(NamedTensor::new(name, view.shape().to_vec(), data)?);
        }
    }
    meta.retain(|k, _| !k.starts_with(CSR_KEY));
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok((out, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, cols: usize, keep_every: usize) -> Vec<f32> {
        (0..rows * cols)
            .map(|i| if i % keep_every == 0 { i as f32 * 0.5 - 3.0 } else { 0.0 })
            .collect()
    }

    /// A shape in the header that does not fit memory is an error naming the tensor, checked
    /// before anything that size is allocated (it would abort the process).
    #[test]
    fn an_impossible_shape_in_the_header_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let w = matrix(4, 90, 10);
        let p = dir.path().join("s.safetensors");
        save_sparse(
            &p,
            &[TensorRef::new("l.weight", &[4, 90], &w).unwrap()],
            &HashMap::new(),
        )
        .unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        let key = format!("{CSR_KEY}l.weight");
        assert_eq!(meta.get(&key).map(String::as_str), Some("4,90"));
        for (dims, want) in [
            (format!("4,{}", usize::MAX), "wider than its 16-bit indices"),
            (format!("4,{}", 1usize << 30), "wider than its 16-bit indices"),
            ("5,90".to_string(), "indptr has 5 entries"),
        ] {
            let mut m = meta.clone();
            m.insert(key.clone(), dims.clone());
            let st = SafeTensors::deserialize(&bytes).unwrap();
            let out = safetensors::tensor::serialize(st.tensors(), &Some(m)).unwrap();
            std::fs::write(&p, out).unwrap();
            let e = load_sparse(&p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("l.weight"), "{dims}: {e}");
        }
        // With 32-bit indices the bound is memory: refused before allocating.
        for cols in [usize::MAX, 1 << 60] {
            let e = Csr::new(4, cols, vec![0; 5], vec![], vec![]).unwrap_err();
            assert_eq!(e, crate::sparse::CsrError::TooLarge { rows: 4, cols });
        }
    }

    #[test]
    fn round_trips_and_shrinks_with_sparsity() {
        let dir = tempfile::tempdir().unwrap();
        let bias = vec![1.0, -2.0, 0.0, 4.0];
        let mut sizes = Vec::new();
        for keep_every in [1, 2, 10, 20] {
            let w = matrix(64, 90, keep_every);
            let ts = [
                TensorRef::new("l.weight", &[64, 90], &w).unwrap(),
                TensorRef::new("l.bias", &[4], &bias).unwrap(),
            ];
            let meta = HashMap::from([("format".to_string(), "test".to_string())]);
            let p = dir.path().join(format!("k{keep_every}.safetensors"));
            save_sparse(&p, &ts, &meta).unwrap();
            // Saved again: the same bytes (the header's keys are sorted, not in hash order).
            let again = dir.path().join("again.safetensors");
            save_sparse(&again, &ts, &meta).unwrap();
            assert_eq!(std::fs::read(&again).unwrap(), std::fs::read(&p).unwrap());
            let (back, m) = load_sparse(&p).unwrap();
            assert_eq!(m, meta);
            assert_eq!(back[0].name, "l.bias");
            assert_eq!(back[0].data, bias);
            assert_eq!((back[1].shape.clone(), back[1].data.clone()), (vec![64, 90], w));
            sizes.push(std::fs::metadata(&p).unwrap().len() as usize);
        }
        // Dense (every entry kept) is stored dense: about 4 bytes a weight plus the header.
        let dense = 4 * 64 * 90 + 16;
        assert!(sizes[0] >= dense && sizes[0] < dense + 512, "{sizes:?}");
        // 50%, 90%, 95% sparse: CSR with u16 indices, 6 bytes a nonzero plus 4 a row.
        for (s, nnz) in sizes[1..].iter().zip([2880, 576, 288]) {
            let want = csr_bytes(64, 90, nnz) + 16;
            assert!(*s >= want && *s < want + 512, "{s} vs {want}");
        }
        assert!(sizes.windows(2).all(|w| w[1] < w[0]), "{sizes:?}");
    }

    #[test]
    fn corrupt_parts_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let w = matrix(8, 8, 4);
        let p = dir.path().join("m.safetensors");
        save_sparse(&p, &[TensorRef::new("w", &[8, 8], &w).unwrap()], &HashMap::new()).unwrap();
        // Claim a shape the stored indices do not fit.
        let (_, header) = {
            let b = std::fs::read(&p).unwrap();
            let (n, h) = SafeTensors::read_metadata(&b).unwrap();
            (n, h.metadata().clone().unwrap())
        };
        assert_eq!(header.get("csr.w").map(String::as_str), Some("8,8"));
        let mut bytes = std::fs::read(&p).unwrap();
        let at = bytes.windows(5).position(|w| w == b"\"8,8\"").unwrap();
        bytes[at + 3] = b'2';
        std::fs::write(&p, &bytes).unwrap();
        let e = load_sparse(&p).unwrap_err().to_string();
        assert!(e.contains("do not fit its shape 8x2"), "{e}");
        let reserved = HashMap::from([("csr.x".to_string(), String::new())]);
        assert!(save_sparse(&p, &[], &reserved).is_err());
    }
}
