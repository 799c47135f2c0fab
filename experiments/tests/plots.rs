//! Charts: SVG structure, PNG pixels, axes, the Pareto front, and the figure builders on the
//! paper's own numbers.

use experiments::analysis::claims::Protocol;
use experiments::analysis::figures::{fig6, fig6_vs_paper, psnr_vs_removed, retraining_curves};
use experiments::plots::{pareto_front, to_png, to_svg, Axis, Chart, Frame, PlotError, Series};
use experiments::replay::paper::{derived_table1, paper_as_rows};
use experiments::replay::record::Table;

fn two_series() -> Chart {
    let mut c = Chart::new("Test <chart>", "x", "y");
    // A horizontal line along y = 0 and a single point at (0, 10), which sets the y range.
    c.series.push(Series::line("flat & low", vec![(0.0, 0.0), (10.0, 0.0)]));
    c.series.push(Series::line("corner", vec![(0.0, 10.0)]));
    c
}

#[test]
fn svg_has_the_series_text_colours_ticks_and_a_legend() {
    let mut c = two_series();
    c.series
        .push(Series::scatter("dots", vec![(2.0, 3.0), (4.0, 5.0), (f64::NAN, 1.0)]));
    c.marked = vec![(2.0, 3.0)];
    c.marked_name = "front".into();
    let svg = to_svg(&c);
    assert!(svg.starts_with("<svg ") && svg.contains(r#"xmlns="http://www.w3.org/2000/svg""#));
    assert!(svg.trim_end().ends_with("</svg>"));
    // Text is real (mixed case, escaped): title, legend names.
    for name in ["flat &amp; low", "corner", "dots", "front", "Test &lt;chart&gt;"] {
        assert!(svg.contains(&format!("\n{name}\n</text>")), "missing {name}");
    }
    assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
    // Distinct colours for the first two series (palette 0 and 1).
    assert!(svg.contains(r##"stroke="#1F77B4""##) && svg.contains(r##"stroke="#FF7F0E""##));
    // Numeric tick labels: y spans 0..10 -> step 2 (10 / 5), labels 0, 2, ..., 10.
    for t in ["0", "2", "4", "6", "8", "10"] {
        assert!(svg.contains(&format!("\n{t}\n</text>")), "tick {t}");
    }
    // 2-px lines: the one two-point line series, and the two line series' legend swatches
    // (the one-point series draws no line, the scatter series none at all).
    let wide = svg
        .lines()
        .filter(|l| l.starts_with("<polyline") && l.contains(r#"stroke-width="2""#))
        .count();
    assert_eq!(wide, 3);
    // Markers: 2 + 1 line points, 2 finite dots, 3 legend swatches = 8 filled circles.
    let filled = svg
        .lines()
        .filter(|l| l.starts_with("<circle") && !l.contains(r#"fill="none""#))
        .count();
    assert_eq!(filled, 8);
    // Rings: the marked point and its legend entry.
    let rings = svg
        .lines()
        .filter(|l| l.starts_with("<circle") && l.contains(r#"fill="none""#))
        .count();
    assert_eq!(rings, 2);
    // The legend sits right of the plot area: every legend text starts beyond its right edge.
    let f = Frame::new(&c, 720, 480).unwrap();
    assert!(svg.contains(&format!(r#"<text x="{}""#, f.legend_x().round() as i32 + 32)));
}

#[test]
fn error_bars_span_the_spread_and_widen_the_axis() {
    let mut c = Chart::new("spread", "x", "y");
    c.series
        .push(Series::line("mean", vec![(0.0, 5.0), (1.0, 6.0)]).with_spread(vec![(0.0, 4.0, 6.0), (1.0, 5.0, 12.0)]));
    let f = Frame::new(&c, 400, 300).unwrap();
    // The y axis covers the bars (12), not only the means (6).
    assert!(f.y.hi >= 12.0);
    let img = image::load_from_memory(&to_png(&c, 400, 300).unwrap())
        .unwrap()
        .to_rgb8();
    let (u, v) = f.to_px(1.0, 9.0).unwrap();
    // Halfway up the second bar, far above the line: the bar's colour.
    assert_eq!(img.get_pixel(u.round() as u32, v.round() as u32).0, [31, 119, 180]);
}

#[test]
fn axes_round_out_to_nice_ticks() {
    // Span 7 / 5 = 1.4 -> step 2; 30 and 37 round out to 30 and 38.
    let a = Axis::covering(&[30.0, 37.0], false);
    assert_eq!((a.lo, a.hi), (30.0, 38.0));
    assert_eq!(a.ticks, vec![30.0, 32.0, 34.0, 36.0, 38.0]);
    // Span 0.45 / 5 = 0.09 -> step 0.1, one decimal.
    let b = Axis::covering(&[0.5, 0.95], false);
    assert_eq!(b.ticks.len(), 6);
    assert_eq!(b.label(b.ticks[1]), "0.6");
    // Log: 1..1000 -> the decades.
    let l = Axis::covering(&[1.0, 1000.0], true);
    assert_eq!(l.ticks, vec![1.0, 10.0, 100.0, 1000.0]);
    assert!((l.frac(10.0) - 1.0 / 3.0).abs() < 1e-12);
    // A single value still gets a non-empty range.
    let s = Axis::covering(&[5.0], false);
    assert!(s.lo < 5.0 && s.hi > 5.0);
}

#[test]
fn png_decodes_to_the_requested_size_with_series_pixels() {
    let c = two_series();
    let (w, h) = (400, 300);
    let bytes = to_png(&c, w, h).unwrap();
    let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (w, h));
    let f = Frame::new(&c, w, h).unwrap();
    let px = |x, y| {
        let (u, v) = f.to_px(x, y).unwrap();
        img.get_pixel(u.round() as u32, v.round() as u32).0
    };
    // Series 0 (palette 0) runs through (5, 0); series 1's marker (palette 1) sits at (0, 10).
    assert_eq!(px(5.0, 0.0), [31, 119, 180]);
    assert_eq!(px(0.0, 10.0), [255, 127, 14]);
    // (5, 5) is between grid lines (ticks every 2) and away from both series: background.
    assert_eq!(px(5.0, 5.0), [255, 255, 255]);
    // Text is drawn: the title's row has black pixels.
    assert!((0..w).any(|x| (8..22).any(|y| img.get_pixel(x, y).0 == [0, 0, 0])));
}

#[test]
fn png_refuses_a_canvas_with_no_plot_area() {
    assert!(matches!(
        to_png(&two_series(), 50, 40),
        Err(PlotError::TooSmall {
            width: 50,
            height: 40,
            ..
        })
    ));
}

#[test]
fn pareto_front_of_hand_made_points() {
    // (cost, quality). (2, 11) and (3, 12) are dominated by (2, 12); NaN is ignored.
    let pts = [
        (1.0, 10.0),
        (2.0, 12.0),
        (2.0, 11.0),
        (3.0, 12.0),
        (0.5, 5.0),
        (4.0, 20.0),
        (f64::NAN, 100.0),
    ];
    assert_eq!(pareto_front(&pts), vec![4, 0, 1, 5]);
    // Equal points dominate neither.
    assert_eq!(pareto_front(&[(1.0, 1.0), (1.0, 1.0)]), vec![0, 1]);
    assert!(pareto_front(&[]).is_empty());
}

#[test]
fn fig6_of_the_paper_rows_is_table1() {
    let c = fig6(&paper_as_rows(), Protocol::MaxOverCheckpoints);
    let names: Vec<&str> = c.series.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        ["one-shot coarse", "one-shot fine", "iterative coarse", "iterative fine"]
    );
    let t = derived_table1();
    for (j, s) in c.series.iter().enumerate() {
        let want: Vec<(f64, f64)> = t.iter().map(|(sp, cols)| (sp * 100.0, cols[j])).collect();
        assert_eq!(s.points, want, "{}", s.name);
    }
    let both = fig6_vs_paper(&paper_as_rows(), Protocol::MaxOverCheckpoints);
    assert_eq!(both.series.len(), 8);
    assert!(both.series[4..]
        .iter()
        .all(|s| s.style.dashed && s.name.starts_with("paper ")));
}

#[test]
fn retraining_curves_have_one_series_per_sparsity() {
    let c = retraining_curves(&paper_as_rows(), Table::A3);
    let names: Vec<&str> = c.series.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["50%", "60%", "70%", "80%", "90%", "95%"]);
    // Table A3 50%: 37.02 at step 0, 36.57 at 30k.
    assert_eq!(c.series[0].points.len(), 7);
    assert_eq!(c.series[0].points[0], (0.0, 37.02));
    assert_eq!(c.series[0].points[6], (30000.0, 36.57));
    assert!(retraining_curves(&paper_as_rows(), Table::Cfp).series.is_empty());
}

#[test]
fn psnr_vs_removed_marks_the_pareto_front() {
    let c = psnr_vs_removed(&paper_as_rows(), Protocol::MaxOverCheckpoints);
    let names: Vec<&str> = c.series.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["A1", "A2", "A3", "A4"]);
    assert!(c.series.iter().all(|s| !s.style.line && s.points.len() == 6));
    // One network pruned by s removes s / 2 of all weights. Iterative coarse (A3) is the best
    // cell at every level and falls with sparsity, so its six points are the whole front.
    let mut front = c.marked.clone();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert_eq!(front, c.series[2].points);
    assert_eq!(front[0], (25.0, 36.57));
}

#[test]
fn fig6_draws_the_spread_over_seeds_as_error_bars() {
    let one = paper_as_rows();
    assert!(fig6(&one, Protocol::MaxOverCheckpoints)
        .series
        .iter()
        .all(|s| s.spread.is_empty()));
    // A second seed 1 dB better everywhere: the mean moves up 0.5 dB, the bars span 1 dB.
    let mut two = one.clone();
    two.extend(one.iter().cloned().map(|mut r| {
        r.seed = 1;
        r.psnr_test += 1.0;
        r
    }));
    let a = fig6(&one, Protocol::MaxOverCheckpoints);
    let b = fig6(&two, Protocol::MaxOverCheckpoints);
    for (sa, sb) in a.series.iter().zip(&b.series) {
        assert_eq!(sb.spread.len(), sa.points.len(), "{}", sb.name);
        for ((&(x, y), &(bx, by)), &(ex, lo, hi)) in sa.points.iter().zip(&sb.points).zip(&sb.spread) {
            assert_eq!((bx, ex), (x, x));
            assert!((by - (y + 0.5)).abs() < 1e-9 && (lo - y).abs() < 1e-9 && (hi - (y + 1.0)).abs() < 1e-9);
        }
    }
}

#[test]
fn a_mosaic_places_every_tile_and_labels_it() {
    use experiments::plots::mosaic::{to_png as mosaic_png, Mosaic, Tile};
    let solid = |c: [u8; 3]| Tile {
        image: image::RgbImage::from_pixel(10, 10, image::Rgb(c)),
        caption: "20.00 dB".into(),
    };
    let (red, green, blue, gold) = ([200, 0, 0], [0, 200, 0], [0, 0, 200], [200, 200, 0]);
    let m = Mosaic {
        title: "Fig. 7: test".into(),
        columns: vec!["first".into(), "last".into()],
        rows: vec![
            ("coarse 60%".into(), vec![Some(solid(red)), Some(solid(green))]),
            ("fine 95%".into(), vec![Some(solid(blue)), None]),
        ],
        reference: Some(solid(gold)),
    };
    assert!(m.has_cells());
    let img = image::load_from_memory(&mosaic_png(&m).unwrap()).unwrap().to_rgb8();
    let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
    // Each 10 px tile is enlarged 20x (nearest neighbour) to 200 x 200 px, drawn once.
    for c in [red, green, blue, gold] {
        assert_eq!(count(c), 200 * 200, "{c:?}");
    }
    // Three columns of tiles (two checkpoints and the ground truth) beside the row labels.
    assert!(img.width() > 3 * 200 && img.width() < 3 * 200 + 250);
    // Labels are drawn: black pixels beside and above the tiles.
    assert!(count([0, 0, 0]) > 200);
    assert!(!Mosaic::default().has_cells());
}
