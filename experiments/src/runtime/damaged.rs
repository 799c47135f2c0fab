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
    set_aside(path, &e.to_string())?;
    Ok(true)
}

/// Moves the damaged file at `path` to [`set_aside_path`], saying so with `why` on one line.
///
/// # Errors
/// The file cannot be moved.
pub fn set_aside(path: &Path, why: &str) -> Result<()> {
    let aside = set_aside_path(path);
    std::fs::rename(path, &aside).with_context(|| format!("setting aside the damaged {}", path.display()))?;
    eprintln!(
        "warning: {} is damaged ({why}); moved to {}, its work runs again",
        path.display(),
        aside.display()
    );
    Ok(())
}

/// The checkpoint at `path`, checked before it is trusted: `None` when there is none, or
/// when it cannot be loaded (truncated, not a checkpoint, a non-finite weight, a shape
/// unlike its config): then it is set aside, said on one line, and the caller redoes it.
///
/// # Errors
/// A damaged file cannot be moved aside.
pub fn checkpoint(path: &Path) -> Result<Option<nerf::Checkpoint>> {
    if !path.is_file() {
        return Ok(None);
    }
    match nerf::Checkpoint::load(path) {
        Ok(ck) => Ok(Some(ck)),
        Err(e) => {
            set_aside(path, &e.to_string())?;
            Ok(None)
        }
    }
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

    #[test]
    fn a_damaged_checkpoint_is_set_aside_and_a_sound_one_loaded() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("ck.safetensors");
        assert!(checkpoint(&p).unwrap().is_none(), "none there");
        let mut config = nerf::Preset::Smoke.config();
        config.field = nerf::FieldConfig::sized(2, 8);
        let model = nerf::Model::new(config.field, 0).unwrap();
        let adam = [&model.coarse, &model.fine].map(|f| nerf::AdamState::new(&f.params));
        let ck = nerf::Checkpoint {
            config,
            model,
            adam,
            step: 3,
        };
        ck.save(&p).unwrap();
        assert_eq!(checkpoint(&p).unwrap().as_ref(), Some(&ck));
        // Cut short, as a copy that stopped halfway leaves it.
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(checkpoint(&p).unwrap().is_none());
        assert!(!p.exists() && set_aside_path(&p).is_file(), "set aside, not deleted");
    }
}
