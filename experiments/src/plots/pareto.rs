//! The Pareto front of (cost, quality) points.

/// Indices of the points no other point dominates, sorted by cost (then index). A point
/// dominates another if its cost is no higher and its quality no lower, one of them strictly;
/// equal points are both kept. Points with a non-finite coordinate are ignored.
///
/// points: (cost, quality), lower cost and higher quality better.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let dominates = |a: (f64, f64), b: (f64, f64)| a.0 <= b.0 && a.1 >= b.1 && (a.0 < b.0 || a.1 > b.1);
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| finite(&points[i]))
        .filter(|&i| !points.iter().filter(|p| finite(p)).any(|&p| dominates(p, points[i])))
        .collect();
    front.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0).then(a.cmp(&b)));
    front
}
