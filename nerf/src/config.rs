//! Typed configuration and the three presets (`smoke`, `reduced`, `paper`).
//!
//! The defaults are the paper's setting; each preset is a diff from them.

use serde::{Deserialize, Serialize};

use crate::error::{NerfError, Result};
use crate::fast::{Engine, Precision};
use crate::field::FieldConfig;
use crate::model::RenderConfig;

/// How a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub steps: usize,
    pub rays_per_step: usize,
    /// Initial learning rate (paper: 5e-4).
    pub lr: f32,
    /// lr(step) = lr * 0.1^(step / lr_decay_steps); the paper's 250 * 1000. Reduced presets
    /// scale it with their step count.
    pub lr_decay_steps: usize,
    /// For the first `precrop_steps`, rays come only from the central `precrop_frac` of each
    /// image (nerf-pytorch's lego guard against the all-white collapse).
    pub precrop_steps: usize,
    pub precrop_frac: f32,
    pub seed: u64,
    /// After this step, a run whose smoothed train PSNR is within `collapse_margin_db` of the
    /// all-white image's is reported collapsed; 0 disables the check.
    pub collapse_check_step: usize,
    pub collapse_margin_db: f32,
    /// Checkpoint every this many steps (0: only at the end).
    pub checkpoint_every: usize,
    /// Initial value of both fields' density bias (`sigma.bias`); `None` keeps PyTorch's
    /// `nn.Linear` init, U(-1/sqrt(W), 1/sqrt(W)), as nerf-pytorch does.
    ///
    /// At depth 8 the trunk's outputs barely vary from sample to sample at init, so the raw
    /// density is about this bias everywhere: at 8x64 and 8x256, seeds 0-7, the density was
    /// positive on either 99-100% or 0% of random samples, by the sign of the bias. When it
    /// is negative the ReLU'd density and its gradient are zero on every sample, and the run
    /// never leaves the all-white image (every depth-8 cell of the capacity sweep). A small
    /// positive value (0.1) keeps the density alive. Not serialised when `None`, so configs
    /// (and the hashes naming finished cells) are unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_bias_init: Option<f32>,
    /// What computes a step's gradients: the fused step (the default) or dfdx (the
    /// reference). A config without the field was trained by dfdx, and dfdx is not written,
    /// so the hashes naming its finished cells are unchanged.
    #[serde(default = "Engine::legacy", skip_serializing_if = "Engine::is_legacy")]
    pub engine: Engine,
    /// The precision of the products' operands (bf16 needs the fused engine). fp32 is not
    /// written.
    #[serde(default, skip_serializing_if = "Precision::is_fp32")]
    pub precision: Precision,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 200_000,
            rays_per_step: 4096,
            lr: 5e-4,
            lr_decay_steps: 250_000,
            precrop_steps: 500,
            precrop_frac: 0.5,
            seed: 0,
            collapse_check_step: 1000,
            collapse_margin_db: 1.5,
            checkpoint_every: 10_000,
            sigma_bias_init: None,
            engine: Engine::Fused,
            precision: Precision::Fp32,
        }
    }
}

/// Everything a training run needs besides the data.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NerfConfig {
    /// Shape of both fields (coarse and fine are structurally identical, as in the paper).
    pub field: FieldConfig,
    pub render: RenderConfig,
    pub train: TrainConfig,
    /// Integer downscale of the scene's images at load time.
    pub downscale: usize,
}

impl Default for NerfConfig {
    /// The paper: 8x256, 64 + 128 samples, 4096 rays per step, 200k steps, full resolution.
    fn default() -> Self {
        Self {
            field: FieldConfig::default(),
            render: RenderConfig::default(),
            train: TrainConfig::default(),
            downscale: 1,
        }
    }
}

/// The named presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Seconds: for tests and CI.
    Smoke,
    /// The default: sized for `lego_100` on a 2-core CPU.
    Reduced,
    /// The paper's exact setting; for machines with far more compute.
    Paper,
}

impl std::str::FromStr for Preset {
    type Err = NerfError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "smoke" => Ok(Self::Smoke),
            "reduced" => Ok(Self::Reduced),
            "paper" => Ok(Self::Paper),
            other => Err(NerfError::Config(format!(
                "unknown preset '{other}' (expected smoke, reduced or paper)"
            ))),
        }
    }
}

impl Preset {
    /// Name as typed on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Smoke => "smoke",
            Self::Reduced => "reduced",
            Self::Paper => "paper",
        }
    }

    /// The preset's configuration.
    pub fn config(self) -> NerfConfig {
        let paper = NerfConfig::default();
        match self {
            Self::Paper => paper,
            // Sized for a 100x100 scene on 2 cores, measured on this workspace's machine:
            // 4x64 fields reach 18.8 dB (test) after 1,000 steps and 20.0 dB after 2,000 at
            // 0.29 s/step; 8x64 (the peer's default) costs 0.43 s/step and, at seed 0 with a
            // 100-step precrop, collapsed into the all-white image; 512 rays halve the step
            // (0.14 s) but also the rays seen. 2,000 steps keep the whole replay (26 cells,
            // ~8,600 steps and ~150 evaluations) under an hour.
            //
            // The capacity sweep on lego_100 at this budget (2,000 x 1,024; `experiments
            // capacity --sigma-bias-init 0.1 --collapse-margin-db 0.5`, 5 test views; record
            // in docs/results-capacity-full-2026-12-15/): at equal steps PSNR still rises
            // with width (4x16 18.56, 4x32 19.47, 4x64 20.10, 4x128 20.92, 4x256 21.65 dB), so
            // the sweep's own choice is the widest and the curve does not saturate: it
            // measures how fast a size learns. Set by training work instead (`experiments
            // budget`, beside the same sweep at 1,000 x 512), more steps beat more width at
            // equal work: 4x64 here scores 20.10 dB for 21.6 TMAC of training, 4x128 at a
            // quarter of the rays 18.88 for 18.1; 4x128 here 20.92 for 72 TMAC, 4x256 at a
            // quarter 20.28 for 65. The frontier (no point better for less work) holds this
            // budget's 4x16, 4x32, 4x64 16+32, 4x64, 8x64, 4x128 and 4x256, and of the
            // quarter's only 4x16, 4x32 (below 2 TMAC) and 4x256 (0.01 dB above 8x64 here,
            // for twice its work). 4x256 costs 12x
            // 4x64's training work (260.5 TMAC) and 12x per image (424 against 35 GMAC) for
            // 1.55 dB. Depth 2 loses 0.53 dB, depth 8 gains 0.17 for 1.6x the work; 16+32
            // samples score 0.11 dB below 32+64 and 64+128 0.02 above. So 4x64 at 32+64
            // stays: the replay's 26 cells fit an hour, and CFP is about the coarse/fine
            // split, which 16 coarse samples would make coarser still.
            Self::Reduced => NerfConfig {
                field: FieldConfig::sized(4, 64),
                render: RenderConfig {
                    n_coarse: 32,
                    n_fine: 64,
                    chunk: 4096,
                },
                train: TrainConfig {
                    steps: 2000,
                    rays_per_step: 1024,
                    lr_decay_steps: 2000,
                    precrop_steps: 200,
                    collapse_check_step: 500,
                    checkpoint_every: 500,
                    ..paper.train
                },
                ..paper
            },
            Self::Smoke => NerfConfig {
                field: FieldConfig::sized(2, 32),
                render: RenderConfig {
                    n_coarse: 16,
                    n_fine: 16,
                    chunk: 4096,
                },
                train: TrainConfig {
                    steps: 200,
                    rays_per_step: 256,
                    lr: 2e-3,
                    lr_decay_steps: 400,
                    precrop_steps: 50,
                    collapse_check_step: 0,
                    checkpoint_every: 100,
                    ..paper.train
                },
                // 50x50 images: the smoke replay renders hundreds of them.
                downscale: 2,
            },
        }
    }
}
