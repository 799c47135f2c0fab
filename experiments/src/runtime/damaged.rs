//! Finished-work records that cannot be read (a truncated or damaged file: every record is
//! written atomically, so only something outside the program makes one): before a run
//! decides what is left to do, such a file is named on stderr and set aside as
//! `<file>.damaged`, and the work it recorded runs again. Nothing is deleted.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;

/// Where a damaged `path` is moved: `<path>.damaged`.
pub fn set_aside_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".damaged");
    PathBuf::from(name)
}

/// Checks the record at `path` reads as JSON of `T`; if it does not, says so naming it and
/// moves it to [`set_aside_path`], so that the caller treats its work as not done. A missing
/// file is left alone. Returns whether the file was set aside.
pub fn set_aside_if_damaged<T: DeserializeOwned>(path: &Path) -> Result<bool> {
    let Ok(text) = std::fs::read(path) else {
        return Ok(false);
    };
    let Err(e) = serde_json::from_slice::<T>(&text) else {
        return Ok(false);
    };
    let aside = set_aside_path(path);
    std::fs::rename(path, &aside).with_context(|| format!("setting aside the damaged {}", path.display()))?;
    eprintln!(
        "warning: {} is damaged ({e}); moved to {}, its work runs again",
        path.display(),
        aside.display()
    );
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_damaged_record_is_set_aside_and_a_good_one_kept() {
        let d = tempfile::tempdir().unwrap();
        let (good, bad) = (d.path().join("good.json"), d.path().join("bad.json"));
        std::fs::write(&good, br#"{"a": 1}"#).unwrap();
        std::fs::write(&bad, br#"{"a": "#).unwrap();
        #[derive(serde::Deserialize)]
        struct R {
            #[allow(dead_code)]
            a: u32,
        }
        assert!(!set_aside_if_damaged::<R>(&good).unwrap());
        assert!(good.is_file());
        assert!(set_aside_if_damaged::<R>(&bad).unwrap());
        assert!(!bad.exists());
        assert_eq!(std::fs::read(set_aside_path(&bad)).unwrap(), br#"{"a": "#);
        assert!(!set_aside_if_damaged::<R>(&d.path().join("missing.json")).unwrap());
    }
}
