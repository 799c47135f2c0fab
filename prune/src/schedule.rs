//! Pruning schedules: what sparsity a scope should have at training step `t`.
//!
//! Steps count from the start of the pruning phase (step 0 is the first step after
//! pre-training). A *round* (an [`Event`]) fires at a step: the trainer re-prunes to
//! the event's sparsity before that step's optimizer update, then trains on. Every
//! schedule is non-decreasing in `t`, because masks only grow. Step counts are fields,
//! so presets can scale them; the `paper_*` constructors give the paper's (§3.1).

use serde::{Deserialize, Serialize};

use crate::error::{check_sparsity, PruneError};

/// A pruning round: at `step`, prune to `sparsity`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// The step at which the round fires.
    pub step: u64,
    /// The sparsity in force from this step on.
    pub sparsity: f64,
}

/// A pruning schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Schedule {
    /// Prune to `sparsity` once at step `at`, then retrain for `retrain` steps.
    OneShot {
        /// Target sparsity.
        sparsity: f64,
        /// The step of the single round.
        at: u64,
        /// Retraining steps after it (the paper: 20,000).
        retrain: u64,
    },
    /// The paper's iterative pruning: round `k` (1-based) fires at `start + (k-1) * every`
    /// and brings the sparsity to `sparsity * k / rounds` (each round prunes
    /// `sparsity / rounds` of the *total* weights: 9%, 18%, ..., 90%); after the last
    /// round's `every` steps, `retrain` more steps.
    Cumulative {
        /// Final sparsity, reached exactly by round `rounds`.
        sparsity: f64,
        /// The step of round 1.
        start: u64,
        /// Number of rounds (the paper: 10).
        rounds: u32,
        /// Steps between rounds (the paper: 1,000).
        every: u64,
        /// Retraining steps after the last round's interval (the paper: 20,000).
        retrain: u64,
    },
    /// Repeated PyTorch `l1_unstructured`: each round prunes `per_round` of what
    /// remains, so after round `k` the sparsity is `1 - (1 - per_round)^k` (10 rounds of
    /// 9% end at 61%, not 90%). Timing as in [`Schedule::Cumulative`].
    ///
    /// PyTorch rounds each call's count separately; here the *sparsity* compounds and the
    /// mask is rounded once per round (`round(s_k * n)`), which can differ from PyTorch's
    /// count by at most one weight per round.
    Compounding {
        /// Fraction of the remaining weights pruned by each round.
        per_round: f64,
        /// The step of round 1.
        start: u64,
        /// Number of rounds.
        rounds: u32,
        /// Steps between rounds.
        every: u64,
        /// Retraining steps after the last round's interval.
        retrain: u64,
    },
    /// Gradual pruning (Zhu & Gupta 2017), beyond the paper: at `t = start + j * every`
    /// for `j = 0..=updates`, `s_t = final + (initial - final) * (1 - j / updates)^3`;
    /// then `retrain` steps after the last update.
    Gradual {
        /// Sparsity at the first update (`s_i`).
        initial: f64,
        /// Sparsity at the last update (`s_f`), `>= initial`.
        #[serde(rename = "final")]
        final_sparsity: f64,
        /// The step of the first update (`t0`).
        start: u64,
        /// Number of update intervals (`n`); there are `n + 1` updates.
        updates: u32,
        /// Steps between updates (`dt`).
        every: u64,
        /// Retraining steps after the last update.
        retrain: u64,
    },
}

fn invalid(reason: String) -> PruneError {
    PruneError::InvalidSchedule { reason }
}

impl Schedule {
    /// The paper's one-shot schedule: prune to `sparsity` at step 0, retrain 20,000 steps.
    pub fn paper_one_shot(sparsity: f64) -> Self {
        Self::OneShot {
            sparsity,
            at: 0,
            retrain: 20_000,
        }
    }

    /// The paper's iterative schedule: 10 cumulative rounds at steps 1,000, 2,000, ...,
    /// 10,000 (step 0 is still dense, as Tables A3/A4 show 37.02 there), then retraining to
    /// step 30,000 (20,000 steps after the last round).
    pub fn paper_iterative(sparsity: f64) -> Self {
        Self::paper_iterative_every(sparsity, 1_000)
    }

    /// [`Schedule::paper_iterative`] on another time axis: rounds `every` steps apart (the
    /// paper's 1,000), everything else scaled alike. The replay's iterative cells use it.
    pub fn paper_iterative_every(sparsity: f64, every: u64) -> Self {
        Self::Cumulative {
            sparsity,
            start: every,
            rounds: 10,
            every,
            // The last round at 10 every, its interval to 11 every, then to 30 every.
            retrain: 19 * every,
        }
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`PruneError::SparsityOutOfRange`] for a sparsity (or `per_round`) outside
    /// `[0, 1]`; [`PruneError::InvalidSchedule`] for zero rounds, updates or interval
    /// (with more than one round), or a gradual schedule with `initial > final`.
    pub fn validate(&self) -> Result<(), PruneError> {
        match *self {
            Self::OneShot { sparsity, .. } => check_sparsity(sparsity).map(drop),
            Self::Cumulative {
                sparsity: s,
                rounds,
                every,
                ..
            }
            | Self::Compounding {
                per_round: s,
                rounds,
                every,
                ..
            } => {
                check_sparsity(s)?;
                if rounds == 0 {
                    return Err(invalid("rounds is 0".to_string()));
                }
                if rounds > 1 && every == 0 {
                    return Err(invalid(format!("every is 0 with {rounds} rounds")));
                }
                Ok(())
            }
            Self::Gradual {
                initial,
                final_sparsity,
                updates,
                every,
                ..
            } => {
                check_sparsity(initial)?;
                check_sparsity(final_sparsity)?;
                if initial > final_sparsity {
                    return Err(invalid(format!(
                        "initial {initial} > final {final_sparsity}: masks cannot shrink"
                    )));
                }
                if updates == 0 {
                    return Err(invalid("updates is 0".to_string()));
                }
                if every == 0 {
                    return Err(invalid("every is 0".to_string()));
                }
                Ok(())
            }
        }
    }

    /// Every round, in step order; the sparsities are non-decreasing.
    ///
    /// # Errors
    /// Those of [`Schedule::validate`].
    pub fn events(&self) -> Result<Vec<Event>, PruneError> {
        self.validate()?;
        Ok(match *self {
            Self::OneShot { sparsity, at, .. } => vec![Event { step: at, sparsity }],
            Self::Cumulative {
                sparsity,
                start,
                rounds,
                every,
                ..
            } => (1..=rounds)
                .map(|k| Event {
                    step: start + u64::from(k - 1) * every,
                    // k / rounds is exactly 1.0 at the last round, so it ends exactly at `sparsity`.
                    sparsity: sparsity * (f64::from(k) / f64::from(rounds)),
                })
                .collect(),
            Self::Compounding {
                per_round,
                start,
                rounds,
                every,
                ..
            } => {
                // Multiplying the remaining fraction round by round keeps it monotone.
                let mut remaining = 1.0;
                (1..=rounds)
                    .map(|k| {
                        remaining *= 1.0 - per_round;
                        Event {
                            step: start + u64::from(k - 1) * every,
                            sparsity: 1.0 - remaining,
                        }
                    })
                    .collect()
            }
            Self::Gradual {
                initial,
                final_sparsity,
                start,
                updates,
                every,
                ..
            } => (0..=updates)
                .map(|j| {
                    let c = 1.0 - f64::from(j) / f64::from(updates);
                    let s = final_sparsity + (initial - final_sparsity) * (c * c * c);
                    Event {
                        step: start + u64::from(j) * every,
                        sparsity: s.clamp(initial, final_sparsity),
                    }
                })
                .collect(),
        })
    }

    /// The sparsity in force at step `t`: that of the last round at or before `t`, 0 before the first.
    ///
    /// # Errors
    /// Those of [`Schedule::validate`].
    pub fn sparsity_at(&self, t: u64) -> Result<f64, PruneError> {
        Ok(self
            .events()?
            .iter()
            .take_while(|e| e.step <= t)
            .last()
            .map_or(0.0, |e| e.sparsity))
    }

    /// The sparsity to prune to if a round fires at step `t`, else `None`.
    ///
    /// # Errors
    /// Those of [`Schedule::validate`].
    pub fn round_at(&self, t: u64) -> Result<Option<f64>, PruneError> {
        Ok(self.events()?.iter().find(|e| e.step == t).map(|e| e.sparsity))
    }

    /// The sparsity after the last round.
    ///
    /// # Errors
    /// Those of [`Schedule::validate`].
    pub fn final_sparsity(&self) -> Result<f64, PruneError> {
        Ok(self.events()?.last().map_or(0.0, |e| e.sparsity))
    }

    /// The schedule's length: the step at which it ends (exclusive), counted from step 0.
    ///
    /// One-shot: `at + retrain`; iterative: `start + rounds * every + retrain` (the
    /// paper's: 10 * 1,000 + 20,000 = 30,000); gradual: `start + updates * every + retrain`.
    pub fn total_steps(&self) -> u64 {
        match *self {
            Self::OneShot { at, retrain, .. } => at + retrain,
            Self::Cumulative {
                start,
                rounds,
                every,
                retrain,
                ..
            }
            | Self::Compounding {
                start,
                rounds,
                every,
                retrain,
                ..
            } => start + u64::from(rounds) * every + retrain,
            Self::Gradual {
                start,
                updates,
                every,
                retrain,
                ..
            } => start + u64::from(updates) * every + retrain,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_iterative_is_nine_percent_a_round() {
        let s = Schedule::paper_iterative(0.9);
        let ev = s.events().unwrap();
        assert_eq!(ev.len(), 10);
        for (k, e) in ev.iter().enumerate() {
            // Round k+1 at step 1000 (k+1), sparsity 0.9 (k+1) / 10 (the paper's 9%, ..., 90%).
            assert_eq!(e.step, 1000 * (k + 1) as u64);
            assert!((e.sparsity - 0.09 * (k + 1) as f64).abs() < 1e-12);
        }
        assert_eq!(ev[9].sparsity, 0.9);
        // Step 0 dense (Tables A3/A4 start at 37.02); the last round at 10,000, then 20,000
        // steps of retraining (paper §3.1): 30,000 in all.
        assert_eq!(s.sparsity_at(0).unwrap(), 0.0);
        assert_eq!((ev[9].step, s.total_steps()), (10_000, 30_000));
        assert_eq!(s.sparsity_at(2_500).unwrap(), ev[1].sparsity);
        assert_eq!(s.round_at(3_000).unwrap(), Some(ev[2].sparsity));
        assert_eq!(s.round_at(3_001).unwrap(), None);
    }

    #[test]
    fn compounding_ends_at_61_percent() {
        let s = Schedule::Compounding {
            per_round: 0.09,
            start: 0,
            rounds: 10,
            every: 1000,
            retrain: 20_000,
        };
        // 1 - 0.91^10 = 0.6105838818818924 (Python), PyTorch's repeated l1_unstructured.
        assert!((s.final_sparsity().unwrap() - 0.610_583_881_881_892_4).abs() < 1e-12);
    }

    #[test]
    fn gradual_follows_the_cubic() {
        let s = Schedule::Gradual {
            initial: 0.0,
            final_sparsity: 0.8,
            start: 100,
            updates: 4,
            every: 10,
            retrain: 50,
        };
        // 0.8 (1 - (1 - j/4)^3) for j = 0..=4: 0, 0.4625, 0.7, 0.7875, 0.8.
        let want = [0.0, 0.4625, 0.7, 0.7875, 0.8];
        let ev = s.events().unwrap();
        for (j, (e, w)) in ev.iter().zip(want).enumerate() {
            assert_eq!(e.step, 100 + 10 * j as u64);
            assert!((e.sparsity - w).abs() < 1e-12, "j={j}: {} vs {w}", e.sparsity);
        }
        assert_eq!(s.sparsity_at(99).unwrap(), 0.0);
        assert_eq!(s.sparsity_at(1_000).unwrap(), 0.8);
        // 100 + 4 * 10 + 50.
        assert_eq!(s.total_steps(), 190);
    }

    #[test]
    fn invalid_parameters_are_typed_errors() {
        assert!(matches!(
            Schedule::paper_one_shot(1.5).validate(),
            Err(PruneError::SparsityOutOfRange { value }) if value == 1.5
        ));
        let zero_rounds = Schedule::Cumulative {
            sparsity: 0.5,
            start: 0,
            rounds: 0,
            every: 1,
            retrain: 0,
        };
        assert!(matches!(zero_rounds.events(), Err(PruneError::InvalidSchedule { .. })));
        let shrinking = Schedule::Gradual {
            initial: 0.5,
            final_sparsity: 0.2,
            start: 0,
            updates: 3,
            every: 1,
            retrain: 0,
        };
        assert!(matches!(shrinking.validate(), Err(PruneError::InvalidSchedule { .. })));
    }

    #[test]
    fn serde_round_trip_uses_kind_tag() {
        let s = Schedule::paper_iterative(0.5);
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"kind\":\"cumulative\""), "{json}");
        assert_eq!(serde_json::from_str::<Schedule>(&json).unwrap(), s);
    }
}
