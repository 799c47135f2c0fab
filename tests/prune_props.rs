//! Property tests for `prune`: exact counts, magnitude order, growth along schedules,
//! scopes, baking and mask files, and the typed errors.

use proptest::prelude::*;
use prune::{
    bake, load_masks, load_tensors, save_masks, save_tensors, views, views_mut, Mask, MaskSet, NameFilter, NamedTensor,
    PruneError, Random, Report, Schedule, Scope, TensorRef,
};

const CASES: u32 = 64;

/// The documented count: `round(s * n)` in f64, half away from zero.
fn expected_count(s: f64, n: usize) -> usize {
    (s * n as f64).round() as usize
}

/// Weights drawn either from a coarse grid (many ties, zeros, both signs) or continuously.
fn weights(n: std::ops::Range<usize>) -> impl Strategy<Value = Vec<f32>> {
    prop_oneof![
        prop::collection::vec((-6i32..=6).prop_map(|k| k as f32 * 0.25), n.clone()),
        prop::collection::vec(-10.0f32..10.0, n),
    ]
}

/// 1 to 4 layers named `l{i}.weight` (shape (rows, cols)) with biases `l{i}.bias`.
fn model() -> impl Strategy<Value = Vec<NamedTensor>> {
    prop::collection::vec((1usize..10, 1usize..10), 1..5).prop_flat_map(|shapes| {
        let tensors: Vec<_> = shapes
            .into_iter()
            .map(|(r, c)| (weights(r * c..r * c + 1), weights(r..r + 1), Just((r, c))))
            .collect();
        tensors.prop_map(|ls| {
            ls.into_iter()
                .enumerate()
                .flat_map(|(i, (w, b, (r, c)))| {
                    [
                        NamedTensor::new(format!("l{i}.weight"), vec![r, c], w).unwrap(),
                        NamedTensor::new(format!("l{i}.bias"), vec![r], b).unwrap(),
                    ]
                })
                .collect()
        })
    })
}

fn one(w: &[f32]) -> Vec<NamedTensor> {
    vec![NamedTensor::new("w.weight", vec![w.len()], w.to_vec()).unwrap()]
}

fn masks_for(ts: &[NamedTensor], scope: &Scope, s: f64) -> MaskSet {
    scope.masks(&views(ts), s, &MaskSet::new()).unwrap()
}

/// Largest pruned |w| and smallest kept |w| over the given (values, mask) pairs.
fn pruned_max_kept_min<'a>(pairs: impl Iterator<Item = (&'a [f32], &'a Mask)>) -> (f32, f32) {
    let (mut pmax, mut kmin) = (0.0f32, f32::INFINITY);
    for (w, m) in pairs {
        for (x, &k) in w.iter().zip(m.keep()) {
            if k {
                kmin = kmin.min(x.abs());
            } else {
                pmax = pmax.max(x.abs());
            }
        }
    }
    (pmax, kmin)
}

fn schedule() -> impl Strategy<Value = Schedule> {
    prop_oneof![
        (0.0f64..=1.0, 0u64..50).prop_map(|(sparsity, at)| Schedule::OneShot {
            sparsity,
            at,
            retrain: 10
        }),
        (0.0f64..=1.0, 1u32..12, 1u64..20).prop_map(|(sparsity, rounds, every)| {
            Schedule::Cumulative {
                sparsity,
                start: 3,
                rounds,
                every,
                retrain: 10,
            }
        }),
        (0.0f64..=1.0, 1u32..12, 1u64..20).prop_map(|(per_round, rounds, every)| {
            Schedule::Compounding {
                per_round,
                start: 0,
                rounds,
                every,
                retrain: 10,
            }
        }),
        (0.0f64..=1.0, 0.0f64..=1.0, 1u32..12, 1u64..20).prop_map(|(a, b, updates, every)| {
            Schedule::Gradual {
                initial: a.min(b),
                final_sparsity: a.max(b),
                start: 5,
                updates,
                every,
                retrain: 10,
            }
        }),
    ]
}

/// y = W x + b for W: (rows, cols).
fn matvec(w: &NamedTensor, b: &NamedTensor, x: &[f32]) -> Vec<f32> {
    let cols = w.shape[1];
    (0..w.shape[0])
        .map(|r| b.data[r] + (0..cols).map(|c| w.data[r * cols + c] * x[c]).sum::<f32>())
        .collect()
}

fn tmp(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("prune_props_{name}"))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn exact_count_for_any_n_and_s(w in weights(1..400), s in 0.0f64..=1.0) {
        let ts = one(&w);
        let m = masks_for(&ts, &Scope::per_layer(), s);
        prop_assert_eq!(m.get("w.weight").unwrap().pruned_count(), expected_count(s, w.len()));
    }

    #[test]
    fn kept_magnitudes_dominate_pruned(ts in model(), s in 0.0f64..=1.0) {
        let m = masks_for(&ts, &Scope::per_layer(), s);
        for t in ts.iter().filter(|t| t.name.ends_with("weight")) {
            let (pmax, kmin) = pruned_max_kept_min(std::iter::once((&t.data[..], m.get(&t.name).unwrap())));
            prop_assert!(pmax <= kmin, "{}: pruned {} > kept {}", t.name, pmax, kmin);
        }
    }

    #[test]
    fn random_pruning_counts_exactly_and_ignores_magnitude(
        ts in model(),
        s in 0.0f64..=1.0,
        seed in any::<u64>(),
        global in any::<bool>(),
    ) {
        let scope = if global { Scope::global() } else { Scope::per_layer() };
        let by = Random { seed };
        let m = scope.masks_by(&by, &views(&ts), s, &MaskSet::new()).unwrap();
        // Exactly magnitude's counts per tensor (per-layer) or in all (global).
        let magnitude = masks_for(&ts, &scope, s);
        if global {
            prop_assert_eq!(m.pruned_count(), magnitude.pruned_count());
        } else {
            for t in ts.iter().filter(|t| t.name.ends_with("weight")) {
                prop_assert_eq!(m.get(&t.name).unwrap().pruned_count(), expected_count(s, t.data.len()));
            }
        }
        // The weights' values do not move the choice: negated and scaled weights give the
        // same masks.
        let mut other = ts.clone();
        for x in other.iter_mut().flat_map(|t| t.data.iter_mut()) {
            *x = -3.0 * *x + 1.0;
        }
        prop_assert_eq!(scope.masks_by(&by, &views(&other), s, &MaskSet::new()).unwrap(), m);
    }

    #[test]
    fn random_pruning_in_rounds_is_random_pruning_in_one_shot(
        ts in model(),
        s in 0.0f64..=1.0,
        seed in any::<u64>(),
        noise in prop::collection::vec(-1.0f32..1.0, 64),
    ) {
        // Rounds at s/3, 2s/3, s with the weights moved between them give the masks of one
        // shot at s: the scores are fixed, so the masks grow along one random order.
        let (scope, by) = (Scope::per_layer(), Random { seed });
        let one_shot = scope.masks_by(&by, &views(&ts), s, &MaskSet::new()).unwrap();
        let (mut moved, mut masks) = (ts.clone(), MaskSet::new());
        for k in 1..=3 {
            for (i, x) in moved.iter_mut().flat_map(|t| t.data.iter_mut()).enumerate() {
                *x += noise[(i + k) % noise.len()];
            }
            scope.prune_by(&by, &mut views_mut(&mut moved), s * k as f64 / 3.0, &mut masks).unwrap();
        }
        prop_assert_eq!(masks, one_shot);
    }

    #[test]
    fn pruning_is_idempotent(ts in model(), s in 0.0f64..=1.0) {
        let scope = Scope::per_layer();
        let mut once = ts.clone();
        let mut masks = MaskSet::new();
        scope.prune(&mut views_mut(&mut once), s, &mut masks).unwrap();
        let first = masks.clone();
        let mut twice = once.clone();
        scope.prune(&mut views_mut(&mut twice), s, &mut masks).unwrap();
        prop_assert_eq!(&masks, &first);
        prop_assert_eq!(&twice, &once);
        // Ranking the already-zeroed weights from scratch picks the same set.
        prop_assert_eq!(masks_for(&once, &scope, s), first);
    }

    #[test]
    fn zero_sparsity_is_a_no_op(ts in model()) {
        let mut pruned = ts.clone();
        let mut masks = MaskSet::new();
        Scope::per_layer().prune(&mut views_mut(&mut pruned), 0.0, &mut masks).unwrap();
        prop_assert_eq!(&pruned, &ts);
        prop_assert_eq!(masks.pruned_count(), 0);
    }

    #[test]
    fn full_sparsity_zeroes_the_scope_only(ts in model(), global in any::<bool>()) {
        let scope = if global { Scope::global() } else { Scope::per_layer() };
        let mut pruned = ts.clone();
        let mut masks = MaskSet::new();
        scope.prune(&mut views_mut(&mut pruned), 1.0, &mut masks).unwrap();
        for (p, t) in pruned.iter().zip(&ts) {
            if t.name.ends_with("weight") {
                prop_assert!(p.data.iter().all(|&x| x == 0.0), "{}", t.name);
            } else {
                prop_assert_eq!(p, t); // biases are outside the default filter
            }
        }
    }

    #[test]
    fn masks_only_grow_along_any_schedule(
        mut ts in model(),
        sched in schedule(),
        global in any::<bool>(),
        noise in prop::collection::vec(-1.0f32..1.0, 64),
    ) {
        let scope = if global { Scope::global() } else { Scope::per_layer() };
        let mut masks = MaskSet::new();
        let mut last_s = 0.0;
        for (k, e) in sched.events().unwrap().into_iter().enumerate() {
            prop_assert!(e.sparsity >= last_s, "schedule decreased: {} -> {}", last_s, e.sparsity);
            prop_assert_eq!(sched.sparsity_at(e.step).unwrap(), e.sparsity);
            last_s = e.sparsity;
            // "Retraining" between rounds moves every weight, pruned ones included (as Adam
            // would without re-application): the ranking must not rely on pruned weights
            // being zero to keep them pruned.
            for (i, x) in ts.iter_mut().flat_map(|t| t.data.iter_mut()).enumerate() {
                *x += 100.0 * noise[(i + 7 * k) % noise.len()];
            }
            let before = masks.clone();
            scope.prune(&mut views_mut(&mut ts), e.sparsity, &mut masks).unwrap();
            prop_assert!(masks.contains(&before), "a pruned weight revived at step {}", e.step);
            // Each unit is exactly at round(s * n): the earlier count never exceeds it.
            let units = scope.units(&views(&ts)).unwrap();
            for u in units {
                let n: usize = u.members.iter().map(|&i| ts[i].data.len()).sum();
                let pruned: usize = u.members.iter().map(|&i| masks.get(&ts[i].name).unwrap().pruned_count()).sum();
                prop_assert_eq!(pruned, expected_count(e.sparsity, n), "unit {}", u.name);
            }
        }
        prop_assert_eq!(sched.sparsity_at(sched.total_steps()).unwrap(), last_s);
    }

    #[test]
    fn lower_sparsity_never_revives(ts in model(), a in 0.0f64..=1.0, b in 0.0f64..=1.0) {
        let (lo, hi) = (a.min(b), a.max(b));
        let scope = Scope::per_layer();
        let high = masks_for(&ts, &scope, hi);
        // Asking for less than is already pruned keeps every pruned weight pruned.
        prop_assert_eq!(scope.masks(&views(&ts), lo, &high).unwrap(), high);
    }

    #[test]
    fn cumulative_ends_exactly_at_s(s in 0.0f64..=1.0, rounds in 1u32..20, every in 1u64..2000, w in weights(1..300)) {
        let sched = Schedule::Cumulative { sparsity: s, start: 0, rounds, every, retrain: 20_000 };
        let ev = sched.events().unwrap();
        prop_assert_eq!(ev.len(), rounds as usize);
        for (k, e) in ev.iter().enumerate() {
            // s * k / rounds after round k (1-based), each round adding s / rounds of the total.
            let want = s * (k + 1) as f64 / rounds as f64;
            prop_assert!((e.sparsity - want).abs() < 1e-12, "round {}: {} vs {}", k + 1, e.sparsity, want);
        }
        prop_assert_eq!(ev.last().unwrap().sparsity, s);
        prop_assert_eq!(sched.total_steps(), u64::from(rounds) * every + 20_000);
        // Driving a mask through every round ends at exactly round(s * n).
        let mut ts = one(&w);
        let mut masks = MaskSet::new();
        for e in &ev {
            Scope::per_layer().prune(&mut views_mut(&mut ts), e.sparsity, &mut masks).unwrap();
        }
        prop_assert_eq!(masks.pruned_count(), expected_count(s, w.len()));
    }

    #[test]
    fn compounding_ends_at_one_minus_q_to_the_k(p in 0.0f64..=1.0, rounds in 1u32..20, w in weights(1..300)) {
        let sched = Schedule::Compounding { per_round: p, start: 0, rounds, every: 1000, retrain: 0 };
        let ev = sched.events().unwrap();
        for (k, e) in ev.iter().enumerate() {
            // 1 - (1 - p)^k, k = 1-based round.
            let want = 1.0 - (1.0 - p).powi(k as i32 + 1);
            prop_assert!((e.sparsity - want).abs() < 1e-12, "round {}: {} vs {}", k + 1, e.sparsity, want);
        }
        let mut ts = one(&w);
        let mut masks = MaskSet::new();
        for e in &ev {
            Scope::per_layer().prune(&mut views_mut(&mut ts), e.sparsity, &mut masks).unwrap();
        }
        prop_assert_eq!(masks.pruned_count(), expected_count(sched.final_sparsity().unwrap(), w.len()));
    }

    #[test]
    fn global_scope_hits_the_total_exactly(ts in model(), s in 0.0f64..=1.0) {
        let m = masks_for(&ts, &Scope::global(), s);
        let weights: Vec<&NamedTensor> = ts.iter().filter(|t| t.name.ends_with("weight")).collect();
        let total: usize = weights.iter().map(|t| t.data.len()).sum();
        prop_assert_eq!(m.pruned_count(), expected_count(s, total));
        prop_assert_eq!(m.numel(), total);
        // One threshold across tensors.
        let (pmax, kmin) = pruned_max_kept_min(weights.iter().map(|t| (&t.data[..], m.get(&t.name).unwrap())));
        prop_assert!(pmax <= kmin, "pruned {} > kept {}", pmax, kmin);
    }

    #[test]
    fn ties_are_broken_by_index_whatever_the_sign(w in weights(1..200), s in 0.0f64..=1.0) {
        let m = masks_for(&one(&w), &Scope::per_layer(), s);
        let keep = m.get("w.weight").unwrap().keep().to_vec();
        // Among equal |w|, every pruned index precedes every kept one.
        for i in 0..w.len() {
            for j in 0..w.len() {
                if w[i].abs() == w[j].abs() && !keep[i] && keep[j] {
                    prop_assert!(i < j, "pruned {} after kept {} at |w| = {}", i, j, w[i].abs());
                }
            }
        }
        // Flipping signs changes nothing: the order is on |w|, then index.
        let neg: Vec<f32> = w.iter().map(|x| -x).collect();
        prop_assert_eq!(masks_for(&one(&neg), &Scope::per_layer(), s), m);
    }

    #[test]
    fn gradients_of_pruned_weights_are_masked(ts in model(), s in 0.0f64..=1.0) {
        let m = masks_for(&ts, &Scope::per_layer(), s);
        let mut grads: Vec<NamedTensor> = ts.iter().map(|t| NamedTensor { data: vec![1.0; t.data.len()], ..t.clone() }).collect();
        m.mask_gradients(&mut views_mut(&mut grads)).unwrap();
        for g in &grads {
            match m.get(&g.name) {
                Some(mask) => {
                    for (x, &k) in g.data.iter().zip(mask.keep()) {
                        prop_assert_eq!(*x, if k { 1.0 } else { 0.0 });
                    }
                }
                None => prop_assert!(g.data.iter().all(|&x| x == 1.0)),
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn baked_model_matches_masked_model(
        ts in model(),
        s in 0.0f64..=1.0,
        x in prop::collection::vec(-2.0f32..2.0, 9),
        case in 0u32..1_000_000,
    ) {
        let masks = masks_for(&ts, &Scope::per_layer(), s);
        let mut masked = ts.clone();
        masks.apply(&mut views_mut(&mut masked)).unwrap();
        let baked = bake(&views(&ts), &masks).unwrap();
        let path = tmp(&format!("baked_{case}.safetensors"));
        save_tensors(&path, &baked).unwrap();
        let mut loaded = load_tensors(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        loaded.sort_by_key(|t| ts.iter().position(|u| u.name == t.name));
        prop_assert_eq!(&loaded, &baked);
        for layer in 0..ts.len() / 2 {
            let (w, b) = (2 * layer, 2 * layer + 1);
            let cols = ts[w].shape[1];
            let want = matvec(&masked[w], &masked[b], &x[..cols]);
            prop_assert_eq!(matvec(&baked[w], &baked[b], &x[..cols]), want.clone());
            prop_assert_eq!(matvec(&loaded[w], &loaded[b], &x[..cols]), want);
        }
        // The report of the baked model counts the kept nonzero weights, once per sample.
        let report = Report::new(&views(&baked), prune::weights_once);
        let kept_nonzero: usize = ts.iter().filter_map(|t| masks.get(&t.name).map(|m| (t, m)))
            .map(|(t, m)| t.data.iter().zip(m.keep()).filter(|(&x, &k)| k && x != 0.0).count())
            .sum();
        prop_assert_eq!(report.nonzero_macs, kept_nonzero as u64);
    }

    #[test]
    fn mask_files_round_trip(ts in model(), s in 0.0f64..=1.0, case in 0u32..1_000_000) {
        let masks = masks_for(&ts, &Scope::global(), s);
        let path = tmp(&format!("masks_{case}.safetensors"));
        save_masks(&path, &masks).unwrap();
        let loaded = load_masks(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        prop_assert_eq!(loaded, masks);
    }
}

#[test]
fn error_cases_are_typed_and_name_the_value() {
    let ts = vec![
        NamedTensor::new("a.weight", vec![2, 2], vec![1.0, -2.0, 3.0, -4.0]).unwrap(),
        NamedTensor::new("a.bias", vec![2], vec![0.0, 0.0]).unwrap(),
    ];
    let v = views(&ts);
    let none = MaskSet::new();

    for bad in [-0.1, 1.0 + 1e-9, f64::NAN] {
        let err = Scope::per_layer().masks(&v, bad, &none).unwrap_err();
        assert!(matches!(err, PruneError::SparsityOutOfRange { value } if value.to_bits() == bad.to_bits()));
    }
    assert!(
        PruneError::SparsityOutOfRange { value: 1.5 }
            .to_string()
            .contains("1.5"),
        "message names the value"
    );

    let err = Scope::per_layer()
        .with_filter(NameFilter::StartsWith("fine.".into()))
        .masks(&v, 0.5, &none)
        .unwrap_err();
    assert!(matches!(err, PruneError::EmptyScope { .. }), "{err}");

    let err = Scope::per_layer()
        .with_group("skip", &["a.weight", "skip.x"])
        .masks(&v, 0.5, &none)
        .unwrap_err();
    assert!(
        matches!(&err, PruneError::UnknownTensor { name } if name == "skip.x"),
        "{err}"
    );

    let mut wrong = MaskSet::new();
    wrong.insert("a.weight", Mask::dense(&[4]));
    let mut owned = ts.clone();
    let err = wrong.apply(&mut views_mut(&mut owned)).unwrap_err();
    assert!(
        matches!(&err, PruneError::ShapeMismatch { name, mask, tensor } if name == "a.weight" && mask == &[4] && tensor == &[2, 2]),
        "{err}"
    );
    assert!(
        err.to_string().contains("[4]") && err.to_string().contains("[2, 2]"),
        "{err}"
    );

    let mut stray = MaskSet::new();
    stray.insert("b.weight", Mask::dense(&[2]));
    assert!(matches!(bake(&v, &stray), Err(PruneError::UnknownTensor { name }) if name == "b.weight"));

    let data = [1.0f32; 3];
    assert!(matches!(
        TensorRef::new("c.weight", &[2, 2], &data),
        Err(PruneError::DataLength {
            expected: 4,
            actual: 3,
            ..
        })
    ));

    let err = load_masks(&tmp("does_not_exist.safetensors")).unwrap_err();
    assert!(matches!(err, PruneError::Io { .. }), "{err}");

    let garbage = tmp("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file").unwrap();
    assert!(matches!(load_masks(&garbage), Err(PruneError::Safetensors { .. })));

    // A float tensor is weights, not a mask: typed, and the message names the tensor.
    let not_mask = tmp("not_mask.safetensors");
    save_tensors(&not_mask, &ts).unwrap();
    let err = load_masks(&not_mask).unwrap_err();
    assert!(
        matches!(&err, PruneError::BadMaskFile { tensor, .. } if tensor == "a.bias" || tensor == "a.weight"),
        "{err}"
    );
    // Right name, wrong dtype (F32).
    let two = NamedTensor::new("mask.a.weight", vec![1], vec![0.0]).unwrap();
    save_tensors(&not_mask, &[two]).unwrap();
    assert!(matches!(load_masks(&not_mask), Err(PruneError::BadMaskFile { .. })));
    // Right name and dtype but a value of 2: rejected, not read as "kept".
    let mut bytes = Vec::new();
    {
        let mut masks = MaskSet::new();
        masks.insert(
            "a.weight",
            Mask::from_keep("a.weight", vec![2], vec![true, false]).unwrap(),
        );
        save_masks(&not_mask, &masks).unwrap();
        bytes.extend(std::fs::read(&not_mask).unwrap());
    }
    let last = bytes.len() - 2; // the u8 data are the file's last 2 bytes: [1, 0]
    assert_eq!(&bytes[last..], &[1, 0]);
    bytes[last] = 2;
    std::fs::write(&not_mask, &bytes).unwrap();
    let err = load_masks(&not_mask).unwrap_err();
    assert!(err.to_string().contains("value 2 at index 0"), "{err}");
    std::fs::remove_file(&not_mask).unwrap();
    std::fs::remove_file(&garbage).unwrap();
}

#[test]
fn atomic_write_leaves_no_temp_file() {
    let dir = tmp("atomic_dir");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.safetensors");
    let mut masks = MaskSet::new();
    masks.insert("w", Mask::dense(&[3]));
    save_masks(&path, &masks).unwrap();
    save_masks(&path, &masks).unwrap(); // overwriting goes through rename too
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("m.safetensors")]);
    // A missing folder is created; a folder that cannot exist (its parent is a file) is an
    // Io error naming it.
    save_masks(&dir.join("missing").join("m.safetensors"), &masks).unwrap();
    let err = save_masks(&path.join("under_a_file.safetensors"), &masks).unwrap_err();
    assert!(
        matches!(err, PruneError::Io { .. }) && err.to_string().contains("m.safetensors"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
