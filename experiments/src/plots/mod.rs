//! Charts: line and scatter series on linear or log axes, with error bars, as SVG or PNG.
//!
//! A [`Chart`] is plain data; [`Frame`] lays it out (plot area, nice ticks, a legend column
//! beside the plot) and plotters draws it (`draw`), into an SVG document ([`to_svg`]) or
//! a bitmap encoded as PNG ([`to_png`]), with text in a bundled font ([`font`]).

mod draw;
pub mod font;
mod frame;
pub mod mosaic;
mod pareto;

pub use draw::SVG_SIZE;
pub use frame::{Axis, Frame};
pub use pareto::pareto_front;

use plotters::prelude::{BitMapBackend, IntoDrawingArea, SVGBackend};

/// The chart as an SVG document at [`SVG_SIZE`].
pub fn to_svg(chart: &Chart) -> String {
    to_svg_sized(chart, SVG_SIZE.0, SVG_SIZE.1)
}

/// [`to_svg`] on a `width` x `height` canvas (grown to 240 x 160 if smaller, which always
/// leaves a plot area: the legend takes at most half the width).
pub fn to_svg_sized(chart: &Chart, width: u32, height: u32) -> String {
    let (width, height) = (width.max(240), height.max(160));
    let f = Frame::new(chart, width, height).expect("240 x 160 leaves a plot area");
    font::register();
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (width, height)).into_drawing_area();
        // The SVG backend writes into a String: it has no failure of its own, and text is
        // written as <text> without rasterising, so drawing cannot fail.
        let _ = draw::draw(chart, &f, &root);
        let _ = root.present();
    }
    s
}

/// The chart as PNG bytes, `width` x `height` px, white background.
///
/// # Errors
/// [`PlotError::TooSmall`] if the canvas leaves no plot area (under about 200 x 100 px);
/// [`PlotError::Draw`] or [`PlotError::Encode`] if drawing or encoding fails.
pub fn to_png(chart: &Chart, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let f = Frame::new(chart, width, height).ok_or_else(|| PlotError::TooSmall {
        width,
        height,
        title: chart.title.clone(),
    })?;
    font::register();
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw::draw(chart, &f, &root)?;
        root.present().map_err(|e| PlotError::Draw {
            title: chart.title.clone(),
            message: e.to_string(),
        })?;
    }
    let img = image::RgbImage::from_raw(width, height, buf).expect("buffer sized width x height x 3");
    encode_png(&img).map_err(|source| PlotError::Encode {
        title: chart.title.clone(),
        source,
    })
}

/// `img` encoded as PNG.
pub fn encode_png(img: &image::RgbImage) -> Result<Vec<u8>, image::ImageError> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageOutputFormat::Png)?;
    Ok(out.into_inner())
}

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
    /// Error bars, `(x, y_low, y_high)`: for example the spread over seeds of a mean.
    pub spread: Vec<(f64, f64, f64)>,
    pub style: Style,
}

impl Series {
    /// A solid line with circle markers.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            spread: Vec::new(),
            style: Style::default(),
        }
    }

    /// Markers only.
    pub fn scatter(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            spread: Vec::new(),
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

    /// The same series with error bars, `(x, y_low, y_high)`.
    pub fn with_spread(mut self, spread: Vec<(f64, f64, f64)>) -> Self {
        self.spread = spread;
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
    #[error("drawing chart {title:?}: {message}")]
    Draw { title: String, message: String },
    #[error("encoding the PNG of chart {title:?}: {source}")]
    Encode { title: String, source: image::ImageError },
}
