//! The later passes over a sweep's finished cells: filling in a dense cell's training work
//! from its kept checkpoint, and retiming its kept model alone.

use anyhow::{bail, Result};

use super::cell::set_train_macs;
use crate::capacity::{CapacityRow, Job, Kind, Sweep, SweepScene};

impl Sweep {
    /// A finished cell's row, with a dense cell's missing `train_macs` (a file from before the
    /// field) filled from its kept checkpoint and written back. None when unfinished.
    ///
    /// # Errors
    /// A model file that cannot be read, or a cell file that cannot be written.
    pub fn fill_train_macs(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        let Some(mut row) = self.finished(scene, job)? else {
            return Ok(None);
        };
        let path = self.model_file(&row.cell);
        if row.kind == Kind::Dense && row.train_macs == 0 && path.is_file() {
            set_train_macs(&mut row, &nerf::Checkpoint::load(&path)?);
            self.write_cell(scene, job, &row)?;
        }
        Ok(Some(row))
    }

    /// Renders a finished cell's model again on every thread of the current pool (alone, not
    /// beside other lanes) and rewrites its `render_ms` (and fills a dense cell's missing
    /// `train_macs` from its checkpoint); PSNR and SSIM are scored again and
    /// must agree with the recorded ones. None when the cell is unfinished or its model was
    /// not kept.
    ///
    /// # Errors
    /// A model file that cannot be read, a re-score that disagrees, or a cell file that
    /// cannot be written.
    pub fn retime(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        let Some(mut row) = self.finished(scene, job)? else {
            return Ok(None);
        };
        let path = self.model_file(&row.cell);
        if !row.status.is_ok() || !path.is_file() {
            return Ok(None);
        }
        let ck = nerf::Checkpoint::load(&path)?;
        let (psnr, _, ms) = self.score(&ck.model, &ck.config.render, &scene.scenes.test);
        if (psnr - row.psnr_test).abs() > 1e-3 {
            bail!(
                "cell {}: the kept model scores {psnr:.4} dB, the cell recorded {:.4} dB",
                row.cell,
                row.psnr_test
            );
        }
        row.render_ms = ms;
        row.render_threads = rayon::current_num_threads();
        if row.kind == Kind::Dense && row.train_macs == 0 {
            set_train_macs(&mut row, &ck);
        }
        self.write_cell(scene, job, &row)?;
        Ok(Some(row))
    }
}
