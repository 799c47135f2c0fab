//! One row of the capacity sweep: a cell's size, cost, scores and timing, as its file and
//! `capacity.csv` hold it; and the partial-training record of an unfinished cell.

use serde::{Deserialize, Serialize};

/// One trained size on one scene: a row of `capacity.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CapacityRow {
    pub scene: String,
    pub cell: String,
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub seed: u64,
    pub steps: usize,
    pub rays_per_step: usize,
    /// A dense size, or how a large model was pruned.
    pub kind: Kind,
    /// The dense cell a pruned model was pruned from (empty for dense models).
    pub from: String,
    /// Target fraction of weights pruned per layer (0 for dense models).
    pub target_sparsity: f64,
    /// Parameters of both fields.
    pub params: usize,
    /// Of which nonzero.
    pub nonzero_params: usize,
    /// Multiply-adds per image: coarse field at the coarse samples, fine at both.
    pub macs_per_image: u64,
    /// Of which with a nonzero weight.
    pub nonzero_macs_per_image: u64,
    /// NaN when training failed (see `status`).
    #[serde(deserialize_with = "nan_if_null")]
    pub psnr_test: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub ssim_test: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub train_s: f64,
    /// Multiply-adds a dense cell's training did, estimated: the weight products of the
    /// forward pass for every ray and sample of the steps it trained, times 3 for the
    /// backward pass (for pruned cells under `--work`, pretraining and retraining; 0 for
    /// other pruned cells and for files from before the field).
    #[serde(default)]
    pub train_macs: u64,
    /// Median over the scored test views of one view's render (inference engine; pruned
    /// models compacted and with layers at most 30% dense sparse).
    #[serde(deserialize_with = "nan_if_null")]
    pub render_ms: f64,
    /// Threads the cell trained on.
    pub threads: usize,
    /// Threads `render_ms` was measured on: the cell's own when it was scored beside the
    /// other lanes, all of them after `capacity --retime` (0 in files from before the field).
    #[serde(default)]
    pub render_threads: usize,
    /// `ok`, or why training stopped (collapse to white, divergence).
    pub status: Outcome,
    /// The sweep's `--work` (training multiply-adds per cell), when every size was given the
    /// same work rather than the same steps; empty otherwise.
    #[serde(default)]
    pub work_budget: Option<f64>,
}

impl CapacityRow {
    /// The size this row trained.
    pub fn size(&self) -> super::Size {
        super::Size {
            width: self.width,
            depth: self.depth,
            n_coarse: self.n_coarse,
            n_fine: self.n_fine,
        }
    }
}

/// What a capacity row holds: a dense size, or a large model pruned one way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Dense,
    OneShot,
    Iterative,
}

impl Kind {
    /// Name as in `capacity.csv`: `dense`, `one-shot` or `iterative`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dense => "dense",
            Self::OneShot => "one-shot",
            Self::Iterative => "iterative",
        }
    }

    /// The kind of a model pruned by `method`.
    pub fn pruned(method: crate::replay::record::Method) -> Self {
        match method {
            crate::replay::record::Method::OneShot => Self::OneShot,
            crate::replay::record::Method::Iterative => Self::Iterative,
        }
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How a cell's training ended: `ok`, or why it stopped (a collapse to white, a divergence,
/// a pretraining that did either): results about the size, saved and reported. Written as
/// the one word `ok` or the reason, as the rows' files always held it.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum Outcome {
    #[default]
    Ok,
    Stopped(String),
}

impl Outcome {
    pub fn is_ok(&self) -> bool {
        *self == Self::Ok
    }
}

impl From<String> for Outcome {
    fn from(s: String) -> Self {
        if s == "ok" {
            Self::Ok
        } else {
            Self::Stopped(s)
        }
    }
}

impl From<Outcome> for String {
    fn from(o: Outcome) -> Self {
        o.to_string()
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ok => f.write_str("ok"),
            Self::Stopped(why) => f.write_str(why),
        }
    }
}

/// JSON has no NaN: serde_json writes it as null (a model whose training failed has no
/// PSNR), and this reads null back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The training seconds behind a dense cell's partial checkpoint (valid for that step only).
#[derive(Serialize, Deserialize)]
pub struct Partial {
    pub step: usize,
    pub train_s: f64,
    /// Threads it trained on: a cell resumes only on as many (the numbers depend on them);
    /// 0 in files from before the field, which are not resumed.
    #[serde(default)]
    pub threads: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_cells_nan_scores_read_back() {
        let text = r#"{"scene":"s","cell":"c","width":4,"depth":2,"n_coarse":8,"n_fine":8,"seed":0,
            "steps":1,"rays_per_step":1,"kind":"dense","from":"","target_sparsity":0.0,"params":1,
            "nonzero_params":1,"macs_per_image":1,"nonzero_macs_per_image":1,"psnr_test":null,
            "ssim_test":null,"train_s":1.5,"render_ms":null,"threads":1,"status":"collapsed"}"#;
        let r: CapacityRow = serde_json::from_str(text).unwrap();
        assert!(r.psnr_test.is_nan() && r.ssim_test.is_nan() && r.render_ms.is_nan());
        assert_eq!((r.train_s, r.render_threads), (1.5, 0));
        assert_eq!(
            (r.kind, &r.status),
            (Kind::Dense, &Outcome::Stopped("collapsed".into()))
        );
        let written = serde_json::to_string(&r).unwrap();
        // Kind and outcome are written as the words the files always held.
        assert!(written.contains(r#""kind":"dense""#) && written.contains(r#""status":"collapsed""#));
        let again: CapacityRow = serde_json::from_str(&written).unwrap();
        assert!(again.psnr_test.is_nan());
        let ok: Outcome = serde_json::from_str(r#""ok""#).unwrap();
        assert!(ok.is_ok() && serde_json::to_string(&ok).unwrap() == r#""ok""#);
        assert_eq!(serde_json::to_string(&Kind::OneShot).unwrap(), r#""one-shot""#);
    }
}
