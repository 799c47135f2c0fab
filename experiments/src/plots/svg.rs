//! A chart as an SVG document.

use std::fmt::Write;

use super::{Chart, Frame, Marker, Rgb};

/// Canvas size of [`to_svg`], px.
pub const SVG_SIZE: (u32, u32) = (720, 480);

/// The chart as SVG at [`SVG_SIZE`]: title, framed plot area with grid, numeric tick labels,
/// axis labels, one `<polyline>` per line series (markers per point), rings on the marked
/// points, and a legend naming every series.
pub fn to_svg(chart: &Chart) -> String {
    to_svg_sized(chart, SVG_SIZE.0, SVG_SIZE.1)
}

/// [`to_svg`] on a `width` x `height` canvas (grown to 240 x 160 if smaller).
pub fn to_svg_sized(chart: &Chart, width: u32, height: u32) -> String {
    let (width, height) = (width.max(240), height.max(160));
    // The legend takes at most half the width, so 240 x 160 always leaves a plot area.
    let f = Frame::new(chart, width, height).expect("240 x 160 leaves a plot area");
    let mut s = String::new();
    let (w, h) = (width, height);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        w as f64 / 2.0,
        esc(&chart.title)
    );
    axes(&mut s, &f, chart);
    for (i, series) in chart.series.iter().enumerate() {
        let col = hex(chart.color(i));
        let px: Vec<(f64, f64)> = series.points.iter().filter_map(|&(x, y)| f.to_px(x, y)).collect();
        if series.style.line {
            let pts: Vec<String> = px.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
            let dash = if series.style.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{col}" stroke-width="2"{dash} points="{}"/>"#,
                pts.join(" ")
            );
        }
        for &(x, y) in &px {
            marker(&mut s, series.style.marker, x, y, &col);
        }
    }
    for &(x, y) in &chart.marked {
        if let Some((x, y)) = f.to_px(x, y) {
            let _ = writeln!(
                s,
                r#"<circle cx="{x:.1}" cy="{y:.1}" r="7" fill="none" stroke="black" stroke-width="1.5"/>"#
            );
        }
    }
    legend(&mut s, &f, chart);
    s.push_str("</svg>\n");
    s
}

fn axes(s: &mut String, f: &Frame, chart: &Chart) {
    for &t in &f.x.ticks {
        let Some((x, _)) = f.to_px(t, f.y.lo) else {
            continue;
        };
        let _ = writeln!(
            s,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#dddddd"/>"##,
            f.top, f.bottom
        );
        let _ = writeln!(
            s,
            r#"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="black"/>"#,
            f.bottom,
            f.bottom + 5.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            f.bottom + 18.0,
            f.x.label(t)
        );
    }
    for &t in &f.y.ticks {
        let Some((_, y)) = f.to_px(f.x.lo, t) else {
            continue;
        };
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#dddddd"/>"##,
            f.left, f.right
        );
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="black"/>"#,
            f.left - 5.0,
            f.left
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
            f.left - 8.0,
            y + 4.0,
            f.y.label(t)
        );
    }
    let _ = writeln!(
        s,
        r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="black"/>"#,
        f.left,
        f.top,
        f.right - f.left,
        f.bottom - f.top
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        (f.left + f.right) / 2.0,
        f.height - 8.0,
        esc(&chart.x_label)
    );
    let (yx, yy) = (16.0, (f.top + f.bottom) / 2.0);
    let _ = writeln!(
        s,
        r#"<text x="{yx:.1}" y="{yy:.1}" text-anchor="middle" transform="rotate(-90 {yx:.1} {yy:.1})">{}</text>"#,
        esc(&chart.y_label)
    );
}

fn legend(s: &mut String, f: &Frame, chart: &Chart) {
    let x = f.legend_x();
    for (i, series) in chart.series.iter().enumerate() {
        let (y, col) = (f.legend_y(i), hex(chart.color(i)));
        if series.style.line {
            let dash = if series.style.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                s,
                r#"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{col}" stroke-width="2"{dash}/>"#,
                y - 4.0,
                x + 24.0,
                y - 4.0
            );
        }
        marker(s, series.style.marker, x + 12.0, y - 4.0, &col);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{y:.1}">{}</text>"#,
            x + 32.0,
            esc(&series.name)
        );
    }
    if !chart.marked.is_empty() {
        let y = f.legend_y(chart.series.len());
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="7" fill="none" stroke="black" stroke-width="1.5"/>"#,
            x + 12.0,
            y - 4.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{y:.1}">{}</text>"#,
            x + 32.0,
            esc(&chart.marked_name)
        );
    }
}

fn marker(s: &mut String, m: Marker, x: f64, y: f64, col: &str) {
    let _ = match m {
        Marker::None => Ok(()),
        Marker::Circle => writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="3.5" fill="{col}"/>"#),
        Marker::Square => writeln!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="7" height="7" fill="{col}"/>"#,
            x - 3.5,
            y - 3.5
        ),
        Marker::Diamond => writeln!(
            s,
            r#"<polygon points="{x:.1},{:.1} {:.1},{y:.1} {x:.1},{:.1} {:.1},{y:.1}" fill="{col}"/>"#,
            y - 4.5,
            x + 4.5,
            y + 4.5,
            x - 4.5
        ),
    };
}

fn hex(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// `text` with XML's special characters escaped.
fn esc(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
