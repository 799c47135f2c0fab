//! Dependency-free charts: line and scatter series on linear or log axes, as SVG or PNG.
//!
//! A [`Chart`] is plain data; [`to_svg`] and [`to_png`] draw the same layout ([`Frame`]).
//! PNG text (title, tick labels, axis labels, legend) uses a built-in 5x7 bitmap font of
//! digits, capital letters and a little punctuation: lower case is drawn as upper case and
//! any other character as a hollow box. That keeps PNGs readable without a font file.

mod font;
mod frame;
mod pareto;
mod png;
mod svg;

pub use frame::{Axis, Frame};
pub use pareto::pareto_front;
pub use png::to_png;
pub use svg::{to_svg, to_svg_sized, SVG_SIZE};

/// Writes `chart` as `dir/name.svg` and `dir/name.png` (960 x 640), each atomically.
pub fn save(chart: &Chart, dir: &std::path::Path, name: &str) -> anyhow::Result<()> {
    nerf::write_atomic(&dir.join(format!("{name}.svg")), to_svg(chart).as_bytes())?;
    nerf::write_atomic(&dir.join(format!("{name}.png")), &to_png(chart, 960, 640)?)?;
    Ok(())
}

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Series colours by index (the Tableau 10 palette): distinct, and legible on white.
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The shape drawn at each point of a series.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    None,
    Circle,
    Square,
    Diamond,
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Style {
    /// `None`: the palette colour of the series' index.
    pub color: Option<Rgb>,
    /// Join the points with a polyline (in the given order); `false` draws markers only.
    pub line: bool,
    pub dashed: bool,
    pub marker: Marker,
}

impl Default for Style {
    fn default() -> Self {
        Self {
            color: None,
            line: true,
            dashed: false,
            marker: Marker::Circle,
        }
    }
}

/// A named set of (x, y) points. Non-finite points, and points with x <= 0 on a log axis,
/// are not drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
}

impl Series {
    /// A solid line with circle markers.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::default(),
        }
    }

    /// Markers only.
    pub fn scatter(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style {
                line: false,
                ..Style::default()
            },
        }
    }

    /// The same series dashed.
    pub fn dashed(mut self) -> Self {
        self.style.dashed = true;
        self
    }

    /// The same series in a fixed colour.
    pub fn with_color(mut self, color: Rgb) -> Self {
        self.style.color = Some(color);
        self
    }
}

/// A chart: series on one pair of axes, with a legend.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Logarithmic x axis (base 10).
    pub log_x: bool,
    /// Points to highlight with rings, e.g. a Pareto front (in data coordinates).
    pub marked: Vec<(f64, f64)>,
    /// Legend entry of the marked points.
    pub marked_name: String,
}

impl Chart {
    /// An empty chart with linear axes.
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            log_x: false,
            marked: Vec::new(),
            marked_name: String::new(),
        }
    }

    /// The colour series `i` is drawn in.
    pub fn color(&self, i: usize) -> Rgb {
        self.series[i].style.color.unwrap_or(PALETTE[i % PALETTE.len()])
    }
}

/// Why a chart could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("image of {width}x{height} px is too small for chart {title:?}: the plot area would be empty")]
    TooSmall { width: u32, height: u32, title: String },
    #[error("encoding the PNG of chart {title:?}: {source}")]
    Encode { title: String, source: image::ImageError },
}
