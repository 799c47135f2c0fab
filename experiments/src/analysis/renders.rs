//! Figs. 7-9 from the cells' renders of the first test view: each figure as one labelled
//! image laid out as the paper's (cells by checkpoints, the ground truth beside them,
//! `figures/fig7.png`), and the renders it shows copied beside it under names that carry
//! their PSNR (`figures/fig7/`).
//!
//! Fig. 7: coarse and fine at 60% and 95% one-shot, at the first, a middle (paper step 5,000)
//! and the last checkpoint. Fig. 8: fine at 70% and 95%, one-shot beside iterative, final.
//! Fig. 9: the dense control beside CFP, final.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use image::RgbImage;
use nerf::write_atomic;

use crate::plots::mosaic::{self, Mosaic, Tile};
use crate::replay::record::{CellResult, Method, Network, Status, Table};
use crate::replay::runner::Layout;

/// A render file of a cell: `test0_step{step}_psnr{psnr}.png`.
struct Render {
    path: PathBuf,
    step: usize,
    psnr: String,
}

fn parse(path: PathBuf) -> Option<Render> {
    let name = path.file_stem()?.to_str()?.to_string();
    let rest = name.strip_prefix("test0_step")?;
    let (step, psnr) = rest.split_once("_psnr")?;
    Some(Render {
        step: step.parse().ok()?,
        psnr: psnr.to_string(),
        path,
    })
}

/// A cell's renders, by step.
fn renders(layout: &Layout, cell: &CellResult) -> Vec<Render> {
    let Ok(entries) = std::fs::read_dir(layout.renders(&cell.spec.id)) else {
        return Vec::new();
    };
    let mut out: Vec<Render> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .filter_map(parse)
        .collect();
    out.sort_by_key(|r| r.step);
    out
}

/// Which of a cell's renders a figure shows.
#[derive(Clone, Copy)]
enum Pick {
    First,
    /// The first render at or after this paper step (the last if none is).
    PaperStep(usize),
    Last,
}

/// The paper step of a cell's render (`None` if no row was taken at its step).
fn paper_step(cell: &CellResult, r: &Render) -> Option<usize> {
    cell.rows
        .iter()
        .find(|row| row.step == r.step)
        .map(|row| row.paper_step)
}

fn pick<'a>(cell: &CellResult, rs: &'a [Render], p: Pick) -> Option<&'a Render> {
    match p {
        Pick::First => rs.first(),
        Pick::Last => rs.last(),
        Pick::PaperStep(at) => rs
            .iter()
            .find(|r| paper_step(cell, r).is_some_and(|s| s >= at))
            .or(rs.last()),
    }
}

fn tile(cell: &CellResult, r: &Render) -> Result<Tile> {
    let image = image::open(&r.path)
        .with_context(|| format!("reading render {}", r.path.display()))?
        .to_rgb8();
    Ok(Tile {
        image,
        caption: caption(cell, r),
    })
}

/// A tile's caption: its PSNR and step; a failed cell's render is shown as what it is, named
/// so (its numbers are in no table).
fn caption(cell: &CellResult, r: &Render) -> String {
    let paper = paper_step(cell, r);
    let at = paper.map_or(format!("step {}", r.step), |p| format!("paper step {p}"));
    match &cell.status {
        Status::Ok => format!("{} dB at {at}", r.psnr),
        s => format!("{s:?}, not counted: {} dB at {at}", r.psnr),
    }
}

/// The figures under `layout.root/figures`, from the seed-0 cells. `truth` is the first test
/// view, drawn beside each figure.
///
/// # Errors
/// A render cannot be read, or a figure cannot be drawn or written.
pub fn write_figures(layout: &Layout, cells: &[CellResult], truth: Option<RgbImage>) -> Result<()> {
    let find = |table: Table, net: Network, method: Method, pct: u32| {
        cells.iter().find(|c| {
            let s = &c.spec;
            let t = if net == Network::Fine { s.fine } else { s.coarse };
            s.table == table
                && s.network == net
                && s.method == method
                && s.seed == 0
                && (t * 100.0).round() as u32 == pct
        })
    };
    let reference = truth.map(|image| Tile {
        image,
        caption: "test view 0".into(),
    });
    let mut fig7 = Mosaic {
        title: "Fig. 7: one-shot pruning during retraining (test view 0)".into(),
        columns: vec![
            "first checkpoint".into(),
            "paper step 5,000".into(),
            "last checkpoint".into(),
        ],
        reference: reference.clone(),
        ..Mosaic::default()
    };
    let picks = [
        Pick::First,
        Pick::PaperStep(crate::replay::paper::PAPER_CHECKPOINT_EVERY),
        Pick::Last,
    ];
    let mut shown: Vec<(&CellResult, &str, Vec<Render>, Vec<usize>)> = Vec::new();
    for (t, net) in [(Table::A1, Network::Coarse), (Table::A2, Network::Fine)] {
        for pct in [60, 95] {
            if let Some(c) = find(t, net, Method::OneShot, pct) {
                let rs = renders(layout, c);
                let mut row = Vec::new();
                let mut idx = Vec::new();
                for p in picks {
                    let r = pick(c, &rs, p);
                    row.push(r.map(|r| tile(c, r)).transpose()?);
                    idx.extend(r.and_then(|r| rs.iter().position(|x| x.step == r.step)));
                }
                fig7.rows.push((format!("{} {pct}%", net.name()), row));
                shown.push((c, "fig7", rs, idx));
            }
        }
    }
    let mut fig8 = Mosaic {
        title: "Fig. 8: the fine network, one-shot against iterative (test view 0)".into(),
        columns: vec!["one-shot".into(), "iterative".into()],
        reference: reference.clone(),
        ..Mosaic::default()
    };
    for pct in [70, 95] {
        let mut row = Vec::new();
        for (t, m) in [(Table::A2, Method::OneShot), (Table::A4, Method::Iterative)] {
            let Some(c) = find(t, Network::Fine, m, pct) else {
                row.push(None);
                continue;
            };
            let rs = renders(layout, c);
            row.push(rs.last().map(|r| tile(c, r)).transpose()?);
            let last = rs.len().checked_sub(1).into_iter().collect();
            shown.push((c, "fig8", rs, last));
        }
        fig8.rows.push((format!("fine {pct}%"), row));
    }
    let mut fig9 = Mosaic {
        title: "Fig. 9: the dense control beside CFP (test view 0)".into(),
        columns: Vec::new(),
        reference,
        ..Mosaic::default()
    };
    let mut row = Vec::new();
    for c in cells
        .iter()
        .filter(|c| matches!(c.spec.table, Table::Dense | Table::Cfp) && c.spec.seed == 0)
    {
        let rs = renders(layout, c);
        fig9.columns.push(if c.spec.table == Table::Cfp {
            format!("CFP {:.0}/{:.0}", c.spec.coarse * 100.0, c.spec.fine * 100.0)
        } else {
            "dense".into()
        });
        row.push(rs.last().map(|r| tile(c, r)).transpose()?);
        let last = rs.len().checked_sub(1).into_iter().collect();
        shown.push((c, "fig9", rs, last));
    }
    fig9.rows.push(("final".into(), row));
    let dir = layout.root.join("figures");
    for (name, m) in [("fig7", &fig7), ("fig8", &fig8), ("fig9", &fig9)] {
        if m.has_cells() {
            write_atomic(&dir.join(format!("{name}.png")), &mosaic::to_png(m)?)?;
        }
    }
    for (cell, fig, rs, idx) in shown {
        for i in idx {
            copy(&rs[i].path, &dir.join(fig), &cell.spec.id)?;
        }
    }
    Ok(())
}

fn copy(src: &Path, dir: &Path, id: &str) -> Result<()> {
    let name = src.file_name().and_then(|s| s.to_str()).unwrap_or("render.png");
    write_atomic(&dir.join(format!("{id}_{name}")), &std::fs::read(src)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_cells_render_is_captioned_as_not_counted() {
        let spec = crate::replay::study::cell(Table::A2, Network::Fine, Method::OneShot, 0.0, 0.9, 0);
        let mut cell = CellResult {
            spec,
            config_hash: String::new(),
            status: Status::Ok,
            message: String::new(),
            rows: Vec::new(),
            threads: 1,
        };
        let r = Render {
            path: PathBuf::from("x.png"),
            step: 40,
            psnr: "21.50".into(),
        };
        assert_eq!(caption(&cell, &r), "21.50 dB at step 40");
        cell.status = Status::Diverged;
        assert_eq!(caption(&cell, &r), "Diverged, not counted: 21.50 dB at step 40");
    }
}
