//! The layout both renderers share: margins, axis ranges, ticks, data-to-pixel mapping.

use super::Chart;

/// Average width of a legend character in px (DejaVu Sans at 12 px per em).
const CHAR_W: f64 = 7.5;

/// One axis: its range (rounded out to ticks) and tick values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
    pub ticks: Vec<f64>,
    /// Decimals the tick labels need.
    pub decimals: usize,
}

impl Axis {
    /// An axis covering `values` (finite, and > 0 when `log`); [0, 1] when there are none.
    pub fn covering(values: &[f64], log: bool) -> Self {
        let (mut lo, mut hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        if lo > hi {
            (lo, hi) = if log { (1.0, 10.0) } else { (0.0, 1.0) };
        }
        if log {
            return Self::decades(lo, hi);
        }
        if hi - lo < 1e-12 * lo.abs().max(1.0) {
            (lo, hi) = (lo - 0.5 * lo.abs().max(1.0), hi + 0.5 * hi.abs().max(1.0));
        }
        let step = nice_step((hi - lo) / 5.0);
        // The 1e-9 keeps a bound that is already a tick (up to rounding) from growing a step.
        let (k0, k1) = ((lo / step + 1e-9).floor() as i64, (hi / step - 1e-9).ceil() as i64);
        let ticks: Vec<f64> = (k0..=k1).map(|k| k as f64 * step).collect();
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        Self {
            lo: k0 as f64 * step,
            hi: k1 as f64 * step,
            log: false,
            ticks,
            decimals,
        }
    }

    fn decades(lo: f64, hi: f64) -> Self {
        let (e0, mut e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        if e1 == e0 {
            e1 += 1;
        }
        let mut ticks = Vec::new();
        for e in e0..=e1 {
            let base = 10f64.powi(e);
            ticks.push(base);
            if e1 - e0 == 1 && e < e1 {
                ticks.extend([2.0 * base, 5.0 * base]);
            }
        }
        Self {
            lo: 10f64.powi(e0),
            hi: 10f64.powi(e1),
            log: true,
            ticks,
            decimals: (-e0).max(0) as usize,
        }
    }

    /// Where `v` lies along the axis, 0 at `lo` and 1 at `hi`.
    pub fn frac(&self, v: f64) -> f64 {
        if self.log {
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }

    /// Whether `v` can be drawn on this axis.
    pub fn accepts(&self, v: f64) -> bool {
        v.is_finite() && (!self.log || v > 0.0)
    }

    /// A tick's label.
    pub fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
            s.trim_start_matches('-').to_string()
        } else {
            s
        }
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

/// Pixel layout of a chart at a size: the plot area and the two axes.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: f64,
    pub height: f64,
    /// Plot area edges, px from the top-left corner.
    pub left: f64,
    pub right: f64,
    pub top: f64,
    pub bottom: f64,
    pub x: Axis,
    pub y: Axis,
}

impl Frame {
    /// The layout of `chart` on a `width` x `height` canvas; `None` if no plot area remains.
    pub fn new(chart: &Chart, width: u32, height: u32) -> Option<Self> {
        let probe = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
        let pts = chart
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .chain(chart.marked.iter());
        let bars = chart
            .series
            .iter()
            .flat_map(|s| s.spread.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]));
        let drawn: Vec<(f64, f64)> = pts
            .copied()
            .chain(bars)
            .filter(|p| probe(p.0, chart.log_x) && probe(p.1, false))
            .collect();
        let xs: Vec<f64> = drawn.iter().map(|p| p.0).collect();
        let ys: Vec<f64> = drawn.iter().map(|p| p.1).collect();
        let mut names: Vec<&str> = chart.series.iter().map(|s| s.name.as_str()).collect();
        if !chart.marked.is_empty() {
            names.push(&chart.marked_name);
        }
        let longest = names.iter().map(|n| n.chars().count()).max();
        let (w, h) = (width as f64, height as f64);
        // Capped at half the canvas: a longer name runs off the right edge instead.
        let legend = longest.map_or(0.0, |n| (48.0 + CHAR_W * n as f64).min(w / 2.0));
        let f = Self {
            width: w,
            height: h,
            left: 64.0,
            right: w - 16.0 - legend,
            top: 40.0,
            bottom: h - 44.0,
            x: Axis::covering(&xs, chart.log_x),
            y: Axis::covering(&ys, false),
        };
        (f.right - f.left >= 16.0 && f.bottom - f.top >= 16.0).then_some(f)
    }

    /// Pixel position of a data point; `None` if it cannot be drawn (non-finite, x <= 0 on log).
    pub fn to_px(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        (self.x.accepts(x) && self.y.accepts(y)).then(|| {
            (
                self.left + self.x.frac(x) * (self.right - self.left),
                self.bottom - self.y.frac(y) * (self.bottom - self.top),
            )
        })
    }

    /// Left edge of the legend column.
    pub fn legend_x(&self) -> f64 {
        self.right + 16.0
    }

    /// Baseline of legend entry `i`.
    pub fn legend_y(&self, i: usize) -> f64 {
        self.top + 12.0 + 18.0 * i as f64
    }
}
