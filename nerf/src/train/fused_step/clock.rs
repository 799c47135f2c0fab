//! The fused step's stopwatch: the stages a step's time is split into, and the clock that
//! charges each lap to one (reading no time when profiling is off).

use std::time::Instant;

/// A stage of the step, as [`StepSplit`] reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The matrix products of both fields, forward and backward.
    Products,
    /// Positional encoding of positions and directions.
    Encoding,
    /// Activations, their derivatives, bias gradients, bf16 rounding.
    Elementwise,
    /// Volume rendering and its backward, the loss gradient.
    Compositing,
    /// Depths along rays (stratified and importance) and sample positions.
    Sampling,
}

/// Seconds spent per stage, summed over the worker threads (so with two threads the total
/// is about twice the step's wall time).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepSplit {
    pub products: f64,
    pub encoding: f64,
    pub elementwise: f64,
    pub compositing: f64,
    pub sampling: f64,
    /// The rest of the workers' time (weight packing, buffers, gradient sums).
    pub other: f64,
}

impl StepSplit {
    /// The sum of every stage.
    pub fn total(&self) -> f64 {
        self.products + self.encoding + self.elementwise + self.compositing + self.sampling + self.other
    }

    /// Adds another split.
    pub fn add(&mut self, o: &StepSplit) {
        self.products += o.products;
        self.encoding += o.encoding;
        self.elementwise += o.elementwise;
        self.compositing += o.compositing;
        self.sampling += o.sampling;
        self.other += o.other;
    }
}

/// A stopwatch that charges the time since its last lap to a stage; does nothing when off.
pub struct Clock {
    last: Option<Instant>,
    pub split: StepSplit,
}

impl Clock {
    /// A running clock when `on`, else one that reads no time.
    pub fn new(on: bool) -> Self {
        Self {
            last: on.then(Instant::now),
            split: StepSplit::default(),
        }
    }

    /// Charges the time since the last lap to `stage`.
    pub fn lap(&mut self, stage: Stage) {
        if let Some(last) = self.last {
            let now = Instant::now();
            let s = (now - last).as_secs_f64();
            let slot = match stage {
                Stage::Products => &mut self.split.products,
                Stage::Encoding => &mut self.split.encoding,
                Stage::Elementwise => &mut self.split.elementwise,
                Stage::Compositing => &mut self.split.compositing,
                Stage::Sampling => &mut self.split.sampling,
            };
            *slot += s;
            self.last = Some(now);
        }
    }

    /// Starts the next lap now, charging the time since the last one to nothing (the
    /// workers charge their own).
    pub fn restart(&mut self) {
        if self.last.is_some() {
            self.last = Some(Instant::now());
        }
    }

    /// Charges the time since the last lap to "other".
    pub fn lap_other(&mut self) {
        if let Some(last) = self.last {
            let now = Instant::now();
            self.split.other += (now - last).as_secs_f64();
            self.last = Some(now);
        }
    }
}
