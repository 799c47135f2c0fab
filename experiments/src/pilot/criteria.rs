//! The testability criteria of a pilot run (pure): is the paper's study judgeable on a model
//! trained this way?

use nerf::FieldConfig;

use super::guidance::{Guidance, HIGH_SPARSITY};
use serde::Serialize;

/// Plateau: at most this many dB gained over the last quarter of training.
pub const PLATEAU_DB: f64 = 0.2;
/// The dense model at least this far above the all-white image (dB).
pub const ABOVE_WHITE_DB: f64 = 15.0;
/// The coarse network matters: removing its guidance costs at least this (dB).
pub const CONTROL_DB: f64 = 1.0;
/// The coarse network matters by the guidance-removed control alone (the fine network on
/// evenly spaced samples): at least this (dB). The untrained-coarse control can cost more
/// without the guidance being worth anything (a bad guide is worse than none).
pub const GUIDANCE_DB: f64 = 1.0;
/// Coarse one-shot 95% loses at least this before retraining (dB); the paper's Table A1
/// loses 10.3 dB there.
pub const COARSE95_DB: f64 = 3.0;
/// Pruning at [`HIGH_SPARSITY`] per layer leaves at least this many weights per output row
/// on average over the layers.
pub const ROW_WEIGHTS: f64 = 6.0;

/// A value against its bar: `None` where the run gives no value (it collapsed, say).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Criterion {
    pub value: Option<f64>,
    pub pass: bool,
}

impl Criterion {
    fn at_least(value: Option<f64>, bar: f64) -> Self {
        Self {
            value,
            pass: value.is_some_and(|v| v >= bar),
        }
    }
    fn at_most(value: Option<f64>, bar: f64) -> Self {
        Self {
            value,
            pass: value.is_some_and(|v| v <= bar),
        }
    }
}

/// The four criteria the pilot can judge from dense runs (the fifth, that retrained cells
/// converge, needs pruned cells: the replay's own verdicts judge it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Judgement {
    /// dB gained over the last quarter of training.
    pub plateau: Criterion,
    /// Final validation PSNR minus the all-white image's.
    pub above_white: Criterion,
    /// The larger drop of the two coarse-network controls.
    pub control: Criterion,
    /// Mean over the layers of the weights per output row left at 95%.
    pub row_weights: Criterion,
    /// What removing the guidance costs (evenly spaced samples), at the last point.
    pub guidance: Criterion,
    /// Coarse one-shot 95%'s drop before retraining, at the last point.
    pub coarse95: Criterion,
}

impl Judgement {
    /// Whether the first four criteria pass (the pilot's criteria before the guidance ones).
    pub fn testable_old(&self) -> bool {
        self.plateau.pass && self.above_white.pass && self.control.pass && self.row_weights.pass
    }
    /// Whether every criterion passes, the guidance ones included.
    pub fn testable(&self) -> bool {
        self.testable_old() && self.guidance.pass && self.coarse95.pass
    }
}

/// The gain over the last quarter of a curve of `(step, psnr)` points that ends at `steps`:
/// the last point's PSNR minus the one at three quarters of `steps`; `None` when either is
/// missing.
pub fn plateau_gain(points: &[(usize, f64)], steps: usize) -> Option<f64> {
    let at = |s: usize| points.iter().find(|p| p.0 == s).map(|p| p.1);
    Some(at(steps)? - at(steps * 3 / 4)?)
}

pub use crate::bridge::pruning::row_weights;

/// Judges a run: its curve of validation PSNRs (ending at `steps`), the all-white PSNR of the
/// same views, the controls' cost (`None` when it did not finish), the guidance at the last
/// point (`None` when not measured) and its field.
pub fn judge(
    points: &[(usize, f64)],
    steps: usize,
    white_db: f64,
    control_cost: Option<f64>,
    guidance: Option<Guidance>,
    field: &FieldConfig,
) -> Judgement {
    let last = points.iter().find(|p| p.0 == steps).map(|p| p.1);
    Judgement {
        plateau: Criterion::at_most(plateau_gain(points, steps), PLATEAU_DB),
        above_white: Criterion::at_least(last.map(|v| v - white_db), ABOVE_WHITE_DB),
        control: Criterion::at_least(control_cost, CONTROL_DB),
        row_weights: Criterion::at_least(Some(row_weights(field, HIGH_SPARSITY).0), ROW_WEIGHTS),
        guidance: Criterion::at_least(guidance.map(|g| g.even_cost()), GUIDANCE_DB),
        coarse95: Criterion::at_least(guidance.map(|g| g.coarse95_drop()), COARSE95_DB),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn width_64_leaves_too_few_weights_per_row_and_width_128_enough() {
        // 4x64: pts.0 63, pts.1 64, pts.2 (skip) 64+63, pts.3 64, sigma 64, feature 64,
        // view 64+27, rgb 32 inputs per row; 5% of each.
        let (mean, least) = row_weights(&FieldConfig::sized(4, 64), 0.95);
        let expect = (63.0 + 64.0 + 127.0 + 64.0 + 64.0 + 64.0 + 91.0 + 32.0) * 0.05 / 8.0;
        assert!(
            (mean - expect).abs() < 1e-9 && (least - 1.6).abs() < 1e-9,
            "{mean} {least}"
        );
        assert!(row_weights(&FieldConfig::sized(4, 128), 0.95).0 >= ROW_WEIGHTS);
        assert!(row_weights(&FieldConfig::sized(4, 64), 0.95).0 < ROW_WEIGHTS);
    }

    #[test]
    fn each_criterion_can_fail_on_its_own() {
        let field = FieldConfig::sized(4, 128);
        let curve = [(0, 10.0), (750, 25.0), (1000, 25.1)];
        let g = |even: f64, c95: f64| {
            Some(Guidance {
                model_db: 25.1,
                even_db: 25.1 - even,
                untrained_db: 23.0,
                coarse95_db: 25.1 - c95,
            })
        };
        let ok = judge(&curve, 1000, 9.6, Some(1.5), g(1.2, 4.0), &field);
        assert!(ok.testable(), "{ok:?}");
        assert!((ok.plateau.value.unwrap() - 0.1).abs() < 1e-9);
        let rising = judge(&[(750, 24.0), (1000, 25.1)], 1000, 9.6, Some(1.5), g(1.2, 4.0), &field);
        assert!(!rising.plateau.pass && rising.above_white.pass);
        let low = judge(&curve, 1000, 10.2, Some(1.5), g(1.2, 4.0), &field);
        assert!(!low.above_white.pass && low.plateau.pass);
        let blind = judge(&curve, 1000, 9.6, Some(0.4), g(1.2, 4.0), &field);
        assert!(!blind.control.pass && !blind.testable());
        let thin = judge(&curve, 1000, 9.6, Some(1.5), g(1.2, 4.0), &FieldConfig::sized(4, 64));
        assert!(!thin.row_weights.pass && thin.plateau.pass);
        // The old criteria met, the guidance ones not: the untrained coarse network costs
        // 2.1 dB, but evenly spaced samples only 0.5, or coarse 95% only 2 dB.
        let unguided = judge(&curve, 1000, 9.6, Some(2.1), g(0.5, 4.0), &field);
        assert!(unguided.testable_old() && !unguided.guidance.pass && unguided.coarse95.pass && !unguided.testable());
        let tolerant = judge(&curve, 1000, 9.6, Some(2.1), g(1.2, 2.0), &field);
        assert!(tolerant.testable_old() && tolerant.guidance.pass && !tolerant.coarse95.pass && !tolerant.testable());
        let unfinished = judge(&curve[..2], 1000, 9.6, None, None, &field);
        assert!(!unfinished.plateau.pass && unfinished.plateau.value.is_none() && !unfinished.control.pass);
        assert!(unfinished.guidance.value.is_none() && !unfinished.coarse95.pass);
    }
}
