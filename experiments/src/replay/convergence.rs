//! Has a retrained curve converged? A rule that knows the checkpoints' noise (pure). A cell
//! retrained until converged stops on it; the claims hold every curve to it.
//!
//! The trend of a curve is the least-squares line through its checkpoints in the last half of
//! retraining (steps from the midpoint of its eligible range on), expressed as the dB it
//! gains across that half. The checkpoint noise is the pooled residual standard deviation of
//! those lines over every retrained curve of a replay (or of the paper's tables): the part of
//! a checkpoint's score that no trend explains. A curve is still **rising** when its trend is
//! both material (above [`MATERIAL_DB`]) and significant (above twice its standard error at
//! the measured noise). A single noisy interval can no longer decide it, and a steady rise
//! hidden under the noise of one interval still does.

/// A trend gains at most this across the last half of retraining and still counts as
/// converged, however precisely it is measured (dB). The paper's own Appendix calls its
/// cells converged 10k steps before the end, where they gain a median 0.24 dB.
pub const MATERIAL_DB: f64 = 0.25;
/// A trend counts as significant above this many standard errors.
pub const SIGNIFICANCE: f64 = 2.0;

/// The least-squares trend of a curve's last half.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trend {
    /// The line's gain across the half: slope times the half's span of steps (dB).
    pub gain_db: f64,
    /// The gain's standard error per dB of checkpoint noise: span / sqrt(Sxx).
    pub se_per_noise: f64,
    /// Points in the half.
    pub points: usize,
    /// Residual sum of squares about the line (dB^2), with `points - 2` degrees of freedom.
    pub rss: f64,
}

impl Trend {
    /// The trend of `points` (step, PSNR; sorted by step, non-finite values left out) over
    /// the last half of their range: `None` with fewer than two finite points there.
    pub fn of(points: &[(f64, f64)]) -> Option<Self> {
        let finite: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        let (first, last) = (finite.first()?.0, finite.last()?.0);
        let mid = first + (last - first) / 2.0;
        let half: Vec<(f64, f64)> = finite.into_iter().filter(|p| p.0 >= mid).collect();
        let n = half.len();
        if n < 2 {
            return None;
        }
        let mx = half.iter().map(|p| p.0).sum::<f64>() / n as f64;
        let my = half.iter().map(|p| p.1).sum::<f64>() / n as f64;
        let sxx: f64 = half.iter().map(|p| (p.0 - mx).powi(2)).sum();
        if sxx <= 0.0 {
            return None;
        }
        let slope = half.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
        let span = half[n - 1].0 - half[0].0;
        let rss = half.iter().map(|p| (p.1 - my - slope * (p.0 - mx)).powi(2)).sum();
        Some(Self {
            gain_db: slope * span,
            se_per_noise: span / sxx.sqrt(),
            points: n,
            rss,
        })
    }

    /// A noiseless trend of three evenly spaced points gaining `gain_db` across the half: what
    /// a summary written by hand (a test, an example) holds.
    pub fn gaining(gain_db: f64) -> Self {
        Self {
            gain_db,
            se_per_noise: std::f64::consts::SQRT_2,
            points: 3,
            rss: 0.0,
        }
    }

    /// Residual degrees of freedom.
    pub fn dof(&self) -> usize {
        self.points.saturating_sub(2)
    }
}

/// The checkpoint noise measured on a set of trends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Pooled residual standard deviation of one checkpoint's score (dB).
    pub sd_db: f64,
    /// Degrees of freedom pooled.
    pub dof: usize,
    /// Curves that contributed (at least three points in their last half).
    pub curves: usize,
}

impl Noise {
    /// Pools the residuals of `trends`; `None` when none has a residual degree of freedom.
    pub fn pooled<'a>(trends: impl IntoIterator<Item = &'a Trend>) -> Option<Self> {
        let (mut rss, mut dof, mut curves) = (0.0, 0, 0);
        for t in trends {
            if t.dof() > 0 {
                rss += t.rss;
                dof += t.dof();
                curves += 1;
            }
        }
        (dof > 0).then(|| Self {
            sd_db: (rss / dof as f64).sqrt(),
            dof,
            curves,
        })
    }
}

/// The rule: a trend above both bars is still rising.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rule {
    pub material_db: f64,
    /// The checkpoint noise the significance bar is drawn from (dB).
    pub noise_sd_db: f64,
}

impl Rule {
    /// The rule at a measured noise, with the default materiality.
    pub fn at(noise_sd_db: f64) -> Self {
        Self {
            material_db: MATERIAL_DB,
            noise_sd_db,
        }
    }

    /// The gain above which `t` is still rising: the larger of the two bars.
    pub fn bar(&self, t: &Trend) -> f64 {
        self.material_db.max(SIGNIFICANCE * self.noise_sd_db * t.se_per_noise)
    }

    /// Whether `t` is still rising.
    pub fn rising(&self, t: &Trend) -> bool {
        t.gain_db > self.bar(t)
    }
}

/// Where a curve rising by `last` dB per doubling of its retraining (`prev` the doubling
/// before), `t` paper steps after its last pruning event at `from`, would gain under
/// `material` per doubling, if each doubling gains `last / prev` of the one before: a paper
/// step, or `None` where the gains do not shrink.
pub fn projected_convergence(from: usize, t: usize, last: f64, prev: f64, material: f64) -> Option<usize> {
    if last <= material {
        return Some(from + t);
    }
    let r = last / prev;
    if !(prev > 0.0 && r > 0.0 && r < 1.0) {
        return None;
    }
    let doublings = ((material / last).ln() / r.ln()).ceil();
    (doublings < 30.0).then(|| from + (t as f64 * doublings.exp2()) as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Gains that halve every doubling fall under the material gain after as many doublings
    /// as it takes; gains that do not shrink project nothing.
    #[test]
    fn a_rising_curve_projects_where_its_gain_per_doubling_falls_under_the_bar() {
        // One-shot, 40k steps in: +1.0 dB over its last doubling, +2.0 over the one before:
        // +0.5 at 80k, +0.25 at 160k.
        assert_eq!(projected_convergence(0, 40_000, 1.0, 2.0, 0.25), Some(160_000));
        // Iterative (last pruning at 10k), 50k steps after it, gains shrinking by 0.8 a
        // doubling: 0.32, 0.256, then 0.205 after three doublings.
        assert_eq!(
            projected_convergence(10_000, 50_000, 0.4, 0.5, 0.25),
            Some(10_000 + 50_000 * 8)
        );
        assert_eq!(projected_convergence(0, 40_000, 1.2, 0.9, 0.25), None);
        assert_eq!(projected_convergence(0, 40_000, 1.2, -0.1, 0.25), None);
        assert_eq!(projected_convergence(0, 40_000, 0.2, 0.9, 0.25), Some(40_000));
    }

    #[test]
    fn the_trend_is_the_least_squares_line_over_the_last_half() {
        // Steps 0..20k; the last half is 10k, 15k, 20k: slope (36.1 - 35.7) / 10k, the
        // middle point 0.3 above the line through the ends.
        let pts = [(0.0, 30.0), (5e3, 35.0), (1e4, 35.7), (1.5e4, 36.2), (2e4, 36.1)];
        let t = Trend::of(&pts).unwrap();
        assert_eq!(t.points, 3);
        assert_relative_eq!(t.gain_db, 0.4, epsilon = 1e-9);
        // Residuals about the line through the mean: -0.1, +0.2, -0.1.
        assert_relative_eq!(t.rss, 0.06, epsilon = 1e-9);
        // span 10k, Sxx = 2 * 5k^2: se = 10k / (5k sqrt 2) = sqrt 2.
        assert_relative_eq!(t.se_per_noise, 2f64.sqrt(), epsilon = 1e-12);
        assert!(Trend::of(&pts[..1]).is_none());
        assert!(Trend::of(&[(0.0, f64::NAN), (1.0, 2.0)]).is_none());
    }

    #[test]
    fn noise_pools_residuals_and_the_rule_needs_a_material_and_significant_rise() {
        // Five checkpoints: the last half is the last three (steps 2, 3, 4).
        let five = |v: [f64; 3]| [(0.0, 0.0), (1.0, 0.5), (2.0, v[0]), (3.0, v[1]), (4.0, v[2])];
        let a = Trend::of(&five([1.0, 1.2, 1.0])).unwrap();
        let b = Trend::of(&five([1.0, 1.0, 1.0])).unwrap();
        // Three points whose last half holds two: a line through them, no residual freedom.
        let two = Trend::of(&[(0.0, 1.0), (1.0, 2.0), (2.0, 2.5)]).unwrap();
        assert_eq!((two.points, two.dof()), (2, 0));
        let n = Noise::pooled([&a, &b, &two]).unwrap();
        assert_eq!((n.dof, n.curves), (2, 2));
        // a's residuals about its flat line at 1.0667: -1/15, +2/15, -1/15: rss = 6/225.
        assert_relative_eq!(a.rss, 6.0 / 225.0, epsilon = 1e-12);
        assert_relative_eq!(n.sd_db, (a.rss / 2.0).sqrt(), epsilon = 1e-12);
        assert!(Noise::pooled([&two]).is_none());

        // A 0.4 dB rise over the half: rising at 0.1 dB noise (bar 2 * 0.1 * sqrt 2 = 0.28),
        // not at 0.2 dB noise (bar 0.57): the same curve, judged by what its scores can tell.
        let rise = Trend::of(&five([30.0, 30.2, 30.4])).unwrap();
        assert_relative_eq!(rise.gain_db, 0.4, epsilon = 1e-9);
        assert!(Rule::at(0.1).rising(&rise));
        assert!(!Rule::at(0.2).rising(&rise));
        // Without noise, a rise under the material bar is converged.
        let small = Trend::of(&five([30.0, 30.05, 30.1])).unwrap();
        assert!(!Rule::at(0.0).rising(&small) && Rule::at(0.0).rising(&rise));
        assert_relative_eq!(Rule::at(0.0).bar(&small), MATERIAL_DB);
    }
}
