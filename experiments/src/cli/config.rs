//! A `NerfConfig` from the command line: the flags of `ConfigArgs` converted once into
//! [`nerf::Overrides`], which the preset applies ([`nerf::Preset::with`]).

use anyhow::Result;
use nerf::{NerfConfig, Overrides};

use crate::cli::ConfigArgs;

impl ConfigArgs {
    /// The flags' changes to the preset, as plain data (what the rooms below `cli` take).
    pub fn overrides(&self) -> Overrides {
        Overrides {
            steps: self.steps,
            width: self.width,
            depth: self.depth,
            nc: self.nc,
            nf: self.nf,
            rays: self.rays,
            seed: self.seed,
            sigma_bias_init: self.sigma_bias_init,
            collapse_margin_db: self.collapse_margin_db,
            engine: self.engine,
            precision: self.precision,
        }
    }
}

/// The preset named in `args` with the overrides applied (see [`nerf::Preset::with`]).
pub fn config_from(args: &ConfigArgs) -> Result<NerfConfig> {
    Ok(args.preset.with(&args.overrides())?)
}
