//! Structured pruning on a NeRF-shaped toy: a trunk with a skip layer that reads both the
//! previous hidden layer and the raw input, a trunk output feeding two consumers (sigma
//! head and feature layer), and an rgb head reading the features and a direction input.

use prune::{views, Block, Layer, NamedTensor, PruneError, Source, Structure};

const X: usize = 3; // position input width
const D: usize = 2; // direction input width

fn input(name: &str, width: usize) -> Source {
    Source::Input {
        name: name.into(),
        width,
    }
}

fn layer(name: &str, out: usize, blocks: &[(&str, Source)], prunable: bool) -> Layer {
    Layer {
        name: name.into(),
        out,
        blocks: blocks
            .iter()
            .map(|(t, s)| Block {
                tensor: t.to_string(),
                source: s.clone(),
            })
            .collect(),
        bias: Some(format!("{name}.bias")),
        prunable,
    }
}

fn structure() -> Structure {
    let l = |n: &str| Source::Layer(n.into());
    Structure {
        layers: vec![
            layer("l0", 4, &[("l0.weight", input("x", X))], true),
            layer("l1", 5, &[("l1.weight", l("l0"))], true),
            layer("skip", 4, &[("skip.h", l("l1")), ("skip.x", input("x", X))], true),
            layer("sigma", 1, &[("sigma.weight", l("skip"))], false),
            layer("feat", 3, &[("feat.weight", l("skip"))], true),
            layer("rgb", 3, &[("rgb.f", l("feat")), ("rgb.d", input("d", D))], false),
        ],
    }
}

/// Deterministic values in (-1, 1) from a 64-bit LCG (Knuth's MMIX constants).
fn lcg(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn params() -> Vec<NamedTensor> {
    let shapes: [(&str, Vec<usize>); 14] = [
        ("l0.weight", vec![4, X]),
        ("l0.bias", vec![4]),
        ("l1.weight", vec![5, 4]),
        ("l1.bias", vec![5]),
        ("skip.h", vec![4, 5]),
        ("skip.x", vec![4, X]),
        ("skip.bias", vec![4]),
        ("sigma.weight", vec![1, 4]),
        ("sigma.bias", vec![1]),
        ("feat.weight", vec![3, 4]),
        ("feat.bias", vec![3]),
        ("rgb.f", vec![3, 3]),
        ("rgb.d", vec![3, D]),
        ("rgb.bias", vec![3]),
    ];
    shapes
        .into_iter()
        .enumerate()
        .map(|(i, (name, shape))| {
            let n = shape.iter().product();
            NamedTensor::new(name, shape, lcg(i as u64 + 1, n)).unwrap()
        })
        .collect()
}

fn get<'a>(ts: &'a [NamedTensor], name: &str) -> &'a NamedTensor {
    ts.iter().find(|t| t.name == name).unwrap()
}

/// y = W x, W: (out, in) row-major, summed left to right.
fn matvec(w: &NamedTensor, x: &[f32]) -> Vec<f32> {
    let (out, inp) = (w.shape[0], w.shape[1]);
    assert_eq!(inp, x.len(), "{}", w.name);
    (0..out)
        .map(|r| {
            let mut acc = 0.0f32;
            for (c, &xc) in x.iter().enumerate() {
                acc += w.data[r * inp + c] * xc;
            }
            acc
        })
        .collect()
}

fn add(mut a: Vec<f32>, b: &[f32]) -> Vec<f32> {
    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
    a
}

fn relu(v: Vec<f32>) -> Vec<f32> {
    v.into_iter().map(|x| x.max(0.0)).collect()
}

fn sigmoid(v: Vec<f32>) -> Vec<f32> {
    v.into_iter().map(|x| 1.0 / (1.0 + (-x).exp())).collect()
}

/// The toy's forward pass, written out by hand: returns (sigma, rgb).
/// l1 uses a sigmoid, so a removed l1 neuron still outputs 0.5: only zeroed consumer
/// columns make the masked network independent of it.
fn forward(ts: &[NamedTensor], x: &[f32], d: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let lin = |w: &str, b: &str, v: &[f32]| add(matvec(get(ts, w), v), &get(ts, b).data);
    let h0 = relu(lin("l0.weight", "l0.bias", x));
    let h1 = sigmoid(lin("l1.weight", "l1.bias", &h0));
    let s = add(matvec(get(ts, "skip.h"), &h1), &matvec(get(ts, "skip.x"), x));
    let h2 = relu(add(s, &get(ts, "skip.bias").data));
    let sigma = lin("sigma.weight", "sigma.bias", &h2);
    let feat = lin("feat.weight", "feat.bias", &h2);
    let c = add(matvec(get(ts, "rgb.f"), &feat), &matvec(get(ts, "rgb.d"), d));
    (sigma, sigmoid(add(c, &get(ts, "rgb.bias").data)))
}

fn inputs() -> Vec<(Vec<f32>, Vec<f32>)> {
    (0..8).map(|i| (lcg(100 + i, X), lcg(200 + i, D))).collect()
}

#[test]
fn compacted_outputs_equal_masked_outputs() {
    let st = structure();
    let p = params();
    for s in [0.25, 0.5, 0.75, 1.0] {
        let mask = st.select(&views(&p), s).unwrap();
        let mut masked = p.clone();
        st.mask_set(&views(&p), &mask)
            .unwrap()
            .apply(&mut prune::views_mut(&mut masked))
            .unwrap();
        let compact = st.compact(&views(&p), &mask).unwrap();
        st.compacted(&mask).unwrap().validate(&views(&compact)).unwrap();
        for (x, d) in inputs() {
            // Exact: the compacted sums skip only terms that are exactly 0 * finite.
            assert_eq!(forward(&masked, &x, &d), forward(&compact, &x, &d), "s = {s}");
        }
    }
}

#[test]
fn compaction_shrinks_rows_and_consumer_columns() {
    let st = structure();
    let p = params();
    let mask = st.select(&views(&p), 0.5).unwrap();
    let compact = st.compact(&views(&p), &mask).unwrap();
    // Kept neurons: l0 4 - round(2.0) = 2, l1 5 - round(2.5) = 2, skip 2, feat 3 - round(1.5) = 1;
    // heads keep theirs (sigma 1, rgb 3).
    let shape = |n: &str| get(&compact, n).shape.clone();
    assert_eq!(shape("l0.weight"), vec![2, X]);
    assert_eq!(shape("l1.weight"), vec![2, 2]);
    assert_eq!(shape("skip.h"), vec![2, 2]);
    assert_eq!(shape("skip.x"), vec![2, X]);
    assert_eq!(shape("sigma.weight"), vec![1, 2]);
    assert_eq!(shape("feat.weight"), vec![1, 2]);
    assert_eq!(shape("rgb.f"), vec![3, 1]);
    assert_eq!(shape("rgb.d"), vec![3, D]);
    assert_eq!(shape("skip.bias"), vec![2]);
    assert_eq!(mask.removed(), 2 + 3 + 2 + 2);
}

#[test]
fn removed_neurons_have_the_smallest_norms() {
    let st = structure();
    let p = params();
    let norms = st.neuron_norms(&views(&p)).unwrap();
    let mask = st.select(&views(&p), 0.5).unwrap();
    for layer in &st.layers {
        let (n, k) = (&norms[&layer.name], &mask.keep[&layer.name]);
        let kept_min = n
            .iter()
            .zip(k)
            .filter(|(_, &k)| k)
            .map(|(&v, _)| v)
            .fold(f32::INFINITY, f32::min);
        let removed_max = n
            .iter()
            .zip(k)
            .filter(|(_, &k)| !k)
            .map(|(&v, _)| v)
            .fold(0.0, f32::max);
        assert!(removed_max <= kept_min, "{}: {removed_max} > {kept_min}", layer.name);
        if !layer.prunable {
            assert!(k.iter().all(|&k| k), "{} is a head", layer.name);
        }
    }
    // The skip layer's norm spans both of its blocks: row 0 over skip.h and skip.x.
    let row0: f32 = get(&p, "skip.h").data[..5]
        .iter()
        .chain(&get(&p, "skip.x").data[..X])
        .map(|w| w * w)
        .sum::<f32>()
        .sqrt();
    assert!((norms["skip"][0] - row0).abs() < 1e-6);
}

#[test]
fn zeroing_rows_alone_is_not_equivalent() {
    // Guard for the test above: with l1's sigmoid, a removed neuron outputs 0.5, so masking
    // only its row and bias (not the consumer columns) changes the outputs.
    let st = structure();
    let p = params();
    let mask = st.select(&views(&p), 0.5).unwrap();
    let full = st.mask_set(&views(&p), &mask).unwrap();
    let mut rows_only = p.clone();
    for t in &mut rows_only {
        if t.name.starts_with("l1.") {
            full.get(&t.name).unwrap().apply(&mut t.view_mut()).unwrap();
        }
    }
    let compact = st.compact(&views(&p), &mask).unwrap();
    let (x, d) = &inputs()[0];
    assert_ne!(forward(&rows_only, x, d), forward(&compact, x, d));
}

#[test]
fn bad_structures_are_typed_errors() {
    let p = params();
    let mut st = structure();
    st.layers.swap(0, 1); // l1 now reads l0 before l0 is defined
    assert!(matches!(
        st.validate(&views(&p)),
        Err(PruneError::InvalidStructure { layer, .. }) if layer == "l1"
    ));
    let mut st = structure();
    st.layers[0].out = 5; // l0.weight is (4, 3)
    assert!(matches!(
        st.validate(&views(&p)),
        Err(PruneError::ShapeMismatch { name, .. }) if name == "l0.weight"
    ));
    let mut st = structure();
    st.layers[3].blocks[0].tensor = "missing".into();
    assert!(matches!(
        st.select(&views(&p), 0.5),
        Err(PruneError::UnknownTensor { name }) if name == "missing"
    ));
    assert!(matches!(
        structure().select(&views(&p), 2.0),
        Err(PruneError::SparsityOutOfRange { value }) if value == 2.0
    ));
}
