//! Typed configuration and the three presets (`smoke`, `reduced`, `paper`).
//!
//! The defaults are the paper's setting; each preset is a diff from them.

use serde::{Deserialize, Serialize};

use crate::error::{NerfError, Result};
use crate::field::FieldConfig;
use crate::kernels::Kernel;
use crate::model::RenderConfig;

/// How a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub steps: usize,
    pub rays_per_step: usize,
    /// Initial learning rate (paper: 5e-4).
    pub lr: f32,
    /// lr(step) = lr * 0.1^(step / lr_decay_steps); the paper's 250 * 1000, 1.25x its
    /// pretraining. `reduced` keeps that ratio; `smoke` (a CI check, not a replay) decays
    /// over twice its 800 steps.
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
    #[serde(default = "TrainEngine::legacy", skip_serializing_if = "TrainEngine::is_legacy")]
    pub engine: TrainEngine,
    /// The precision of the products' operands (bf16 needs the fused engine). fp32 is not
    /// written.
    #[serde(default, skip_serializing_if = "Precision::is_fp32")]
    pub precision: Precision,
}

impl TrainConfig {
    /// The one check that its engine computes in its precision: dfdx computes in fp32 only.
    ///
    /// # Errors
    /// [`NerfError::Config`] naming both.
    pub fn check_engine(&self) -> Result<()> {
        if self.engine == TrainEngine::Dfdx && self.precision != Precision::Fp32 {
            return Err(NerfError::Config(format!(
                "precision {} needs the fused engine (dfdx computes in fp32)",
                self.precision.name()
            )));
        }
        Ok(())
    }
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
            engine: TrainEngine::Fused,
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

/// Pretraining steps of [`Preset::Testable`].
const TESTABLE_STEPS: usize = 8_000;
/// Pretraining steps of [`Preset::Regime`].
const REGIME_STEPS: usize = 24_000;

/// The named presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Seconds: for tests and CI.
    Smoke,
    /// The default: sized for `lego_100` on a 2-core CPU.
    Reduced,
    /// The smallest scale the pilot found at which the paper's claims can be judged on a
    /// 2-core CPU: a field wide enough that 95% pruning leaves weights in every row, trained
    /// long enough to flatten (`experiments pilot`; docs/README.md has its record).
    Testable,
    /// Where the coarse network matters: `lego_200`, a 4x128 field on 8 + 16 samples, 24k
    /// pretraining steps. The regime pilot's first candidate whose coarse guidance is worth
    /// more than 1 dB over evenly spaced samples (docs/README.md has its record).
    Regime,
    /// The paper's exact setting; for machines with far more compute.
    Paper,
}

impl std::str::FromStr for Preset {
    type Err = NerfError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "smoke" => Ok(Self::Smoke),
            "reduced" => Ok(Self::Reduced),
            "testable" => Ok(Self::Testable),
            "regime" => Ok(Self::Regime),
            "paper" => Ok(Self::Paper),
            other => Err(NerfError::Config(format!(
                "unknown preset '{other}' (expected smoke, reduced, testable, regime or paper)"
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
            Self::Testable => "testable",
            Self::Regime => "regime",
            Self::Paper => "paper",
        }
    }

    /// The scene folder under `data/` the preset is sized for.
    pub fn scene(self) -> &'static str {
        match self {
            Self::Regime => "lego_200",
            _ => "lego_100",
        }
    }

    /// The preset's configuration.
    pub fn config(self) -> NerfConfig {
        let paper = NerfConfig::default();
        match self {
            Self::Paper => paper,
            // The README's main job: the whole replay of the paper on a 100x100 scene in
            // about 20 minutes on 2 cores. Chosen by the pilot (docs/README.md): at equal
            // training work, more steps of fewer rays and samples train further. Learning-rate
            // decay over 1.25x the pretraining length, the paper's 250k for 200k, so the rate
            // at pruning is the paper's (0.1^0.8 of it).
            Self::Reduced => NerfConfig {
                field: FieldConfig::sized(4, 64),
                render: RenderConfig {
                    n_coarse: 16,
                    n_fine: 32,
                    chunk: 4096,
                },
                train: TrainConfig {
                    steps: 4000,
                    rays_per_step: 512,
                    lr_decay_steps: 5000,
                    precrop_steps: 200,
                    collapse_check_step: 500,
                    checkpoint_every: 1000,
                    ..paper.train
                },
                ..paper
            },
            Self::Testable => NerfConfig {
                field: FieldConfig::sized(4, 128),
                render: RenderConfig {
                    n_coarse: 16,
                    n_fine: 32,
                    chunk: 4096,
                },
                train: TrainConfig {
                    steps: TESTABLE_STEPS,
                    rays_per_step: 256,
                    lr_decay_steps: TESTABLE_STEPS * 5 / 4,
                    precrop_steps: 200,
                    collapse_check_step: 500,
                    checkpoint_every: 500,
                    ..paper.train
                },
                ..paper
            },
            // The pilot's candidate `lego_200:4x128:8+16:256:24000` exactly (the `reduced`
            // preset with its levers), so its seed-0 run is this preset's pretraining.
            Self::Regime => {
                let reduced = Self::Reduced.config();
                NerfConfig {
                    field: FieldConfig::sized(4, 128),
                    render: RenderConfig {
                        n_coarse: 8,
                        n_fine: 16,
                        ..reduced.render
                    },
                    train: TrainConfig {
                        steps: REGIME_STEPS,
                        rays_per_step: 256,
                        lr_decay_steps: REGIME_STEPS * 5 / 4,
                        checkpoint_every: REGIME_STEPS / 16,
                        ..reduced.train
                    },
                    ..reduced
                }
            }
            // Tests and CI. 800 steps (not fewer) so the smoke lego learns to about 19 dB,
            // 10 above white: at 200 it sat at 12 and the smoke replay's tables could not tell
            // a pruning bug from noise; now the fine network's fall with sparsity shows.
            Self::Smoke => NerfConfig {
                field: FieldConfig::sized(2, 32),
                render: RenderConfig {
                    n_coarse: 16,
                    n_fine: 16,
                    chunk: 4096,
                },
                train: TrainConfig {
                    steps: 800,
                    rays_per_step: 256,
                    lr: 2e-3,
                    lr_decay_steps: 1600,
                    precrop_steps: 200,
                    collapse_check_step: 0,
                    checkpoint_every: 400,
                    ..paper.train
                },
                // 50x50 images: the smoke replay renders hundreds of them.
                downscale: 2,
            },
        }
    }
}

/// Which implementation computes a training step's gradients.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainEngine {
    /// The fields on dfdx's tape, one fused layer at a time ([`crate::render::renderer::train_grads`]),
    /// the reference.
    Dfdx,
    /// The whole step fused block by block ([`crate::train::fused_step::train_grads_fused`]).
    #[default]
    Fused,
}

impl TrainEngine {
    /// The name used on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dfdx => "dfdx",
            Self::Fused => "fused",
        }
    }

    /// What configs written before the fused engine existed trained with.
    pub fn legacy() -> Self {
        Self::Dfdx
    }

    /// True for [`TrainEngine::legacy`] (not written into configs, so their hashes are unchanged).
    pub fn is_legacy(&self) -> bool {
        *self == Self::legacy()
    }
}

impl std::str::FromStr for Precision {
    type Err = crate::NerfError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "fp32" => Ok(Self::Fp32),
            "bf16" => Ok(Self::Bf16),
            other => Err(crate::NerfError::Config(format!(
                "unknown precision '{other}' (expected fp32 or bf16)"
            ))),
        }
    }
}

impl std::str::FromStr for TrainEngine {
    type Err = crate::NerfError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "dfdx" => Ok(Self::Dfdx),
            "fused" => Ok(Self::Fused),
            other => Err(crate::NerfError::Config(format!(
                "unknown engine '{other}' (expected dfdx or fused)"
            ))),
        }
    }
}

/// The precision of the products' operands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// fp32 operands and sums.
    #[default]
    Fp32,
    /// bfloat16 operands, fp32 sums.
    Bf16,
}

impl Precision {
    /// The name used on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fp32 => "fp32",
            Self::Bf16 => "bf16",
        }
    }

    /// The kernel for this precision's products on this CPU: [`Kernel::detect`] for fp32;
    /// for bf16 [`Kernel::detect_bf16`], the CPU's bf16 kernel where it has one, otherwise an
    /// fp32 kernel on operands the step rounds.
    pub fn kernel(self) -> Kernel {
        match self {
            Self::Fp32 => Kernel::detect(),
            Self::Bf16 => Kernel::detect_bf16(),
        }
    }

    /// True for fp32 (the default, not written into configs).
    pub fn is_fp32(&self) -> bool {
        *self == Self::Fp32
    }
}
