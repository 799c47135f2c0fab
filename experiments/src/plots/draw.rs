//! A chart drawn through plotters, one code path for SVG and PNG: the [`Frame`]'s layout
//! (plot area, ticks, legend column right of the plot, so the legend never covers data),
//! text in the bundled DejaVu Sans.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;

use super::font::text;
use super::{Chart, Frame, Marker, PlotError, Rgb};

/// Canvas size of [`super::to_svg`], px.
pub const SVG_SIZE: (u32, u32) = (720, 480);

const GRID: RGBColor = RGBColor(221, 221, 221);

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

fn px((x, y): (f64, f64)) -> (i32, i32) {
    (x.round() as i32, y.round() as i32)
}

/// Draws `chart` laid out by `f` onto `root` (the whole canvas).
pub fn draw<DB: DrawingBackend>(chart: &Chart, f: &Frame, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
    body(chart, f, root).map_err(|e| PlotError::Draw {
        title: chart.title.clone(),
        message: e.to_string(),
    })
}

type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn body<DB: DrawingBackend>(chart: &Chart, f: &Frame, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        chart.title.clone(),
        px((f.width / 2.0, 20.0)),
        text(19.0, Pos::new(HPos::Center, VPos::Center)),
    ))?;
    axes(root, f, chart)?;
    for (i, series) in chart.series.iter().enumerate() {
        let col = rgb(chart.color(i));
        for &(x, lo, hi) in &series.spread {
            if let (Some(a), Some(b)) = (f.to_px(x, lo), f.to_px(x, hi)) {
                let (a, b) = (px(a), px(b));
                let mid = (a.1 + b.1) / 2;
                root.draw(&ErrorBar::new_vertical(a.0, b.1, mid, a.1, col.stroke_width(1), 8))?;
            }
        }
        let pts: Vec<(i32, i32)> = series
            .points
            .iter()
            .filter_map(|&(x, y)| f.to_px(x, y))
            .map(px)
            .collect();
        if series.style.line && pts.len() > 1 {
            line(root, pts.clone(), series.style.dashed, col)?;
        }
        for &p in &pts {
            marker(root, series.style.marker, p, col)?;
        }
    }
    for p in chart.marked.iter().filter_map(|&(x, y)| f.to_px(x, y)) {
        root.draw(&Circle::new(px(p), 7, BLACK.stroke_width(2)))?;
    }
    legend(root, f, chart)
}

fn line<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    pts: Vec<(i32, i32)>,
    dashed: bool,
    col: RGBColor,
) -> Drawn<DB> {
    let style = col.stroke_width(2);
    if dashed {
        for seg in DashedLineSeries::new(pts, 7, 5, style) {
            root.draw(&seg)?;
        }
        Ok(())
    } else {
        root.draw(&PathElement::new(pts, style))
    }
}

fn marker<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    m: Marker,
    (x, y): (i32, i32),
    col: RGBColor,
) -> Drawn<DB> {
    match m {
        Marker::None => Ok(()),
        Marker::Circle => root.draw(&Circle::new((x, y), 4, col.filled())),
        Marker::Square => root.draw(&Rectangle::new([(x - 4, y - 4), (x + 4, y + 4)], col.filled())),
        Marker::Diamond => root.draw(&Polygon::new(
            vec![(x, y - 5), (x + 5, y), (x, y + 5), (x - 5, y)],
            col.filled(),
        )),
    }
}

fn axes<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Frame, chart: &Chart) -> Drawn<DB> {
    let tick = text(15.0, Pos::new(HPos::Center, VPos::Top));
    for &t in &f.x.ticks {
        let Some((x, _)) = f.to_px(t, f.y.lo) else {
            continue;
        };
        let x = x.round() as i32;
        let (top, bottom) = (f.top.round() as i32, f.bottom.round() as i32);
        root.draw(&PathElement::new(vec![(x, top), (x, bottom)], GRID))?;
        root.draw(&PathElement::new(vec![(x, bottom), (x, bottom + 5)], BLACK))?;
        root.draw(&Text::new(f.x.label(t), (x, bottom + 8), tick.clone()))?;
    }
    let tick = text(15.0, Pos::new(HPos::Right, VPos::Center));
    for &t in &f.y.ticks {
        let Some((_, y)) = f.to_px(f.x.lo, t) else {
            continue;
        };
        let y = y.round() as i32;
        let (left, right) = (f.left.round() as i32, f.right.round() as i32);
        root.draw(&PathElement::new(vec![(left, y), (right, y)], GRID))?;
        root.draw(&PathElement::new(vec![(left - 5, y), (left, y)], BLACK))?;
        root.draw(&Text::new(f.y.label(t), (left - 8, y), tick.clone()))?;
    }
    root.draw(&Rectangle::new(
        [px((f.left, f.top)), px((f.right, f.bottom))],
        BLACK.stroke_width(1),
    ))?;
    root.draw(&Text::new(
        chart.x_label.clone(),
        px(((f.left + f.right) / 2.0, f.height - 12.0)),
        text(16.0, Pos::new(HPos::Center, VPos::Center)),
    ))?;
    let rotated = text(16.0, Pos::new(HPos::Center, VPos::Center)).transform(FontTransform::Rotate270);
    root.draw(&Text::new(
        chart.y_label.clone(),
        px((14.0, (f.top + f.bottom) / 2.0)),
        rotated,
    ))
}

fn legend<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Frame, chart: &Chart) -> Drawn<DB> {
    let x = f.legend_x().round() as i32;
    let label = text(15.0, Pos::new(HPos::Left, VPos::Center));
    for (i, series) in chart.series.iter().enumerate() {
        let (y, col) = ((f.legend_y(i) - 4.0).round() as i32, rgb(chart.color(i)));
        if series.style.line {
            line(root, vec![(x, y), (x + 24, y)], series.style.dashed, col)?;
        }
        marker(root, series.style.marker, (x + 12, y), col)?;
        root.draw(&Text::new(series.name.clone(), (x + 32, y), label.clone()))?;
    }
    if !chart.marked.is_empty() {
        let y = (f.legend_y(chart.series.len()) - 4.0).round() as i32;
        root.draw(&Circle::new((x + 12, y), 7, BLACK.stroke_width(2)))?;
        root.draw(&Text::new(chart.marked_name.clone(), (x + 32, y), label))?;
    }
    Ok(())
}
