//! A static 3-D kd-tree for nearest-neighbour and k-nearest queries on point clouds.
//!
//! Implicit layout: the points are reordered once so that every subtree is a contiguous range
//! whose middle element is the splitting point (median split on the widest axis of the range).
//! Building is `O(n log n)`; queries allocate nothing beyond the caller's output buffer.
//! Results name points by their *tree position*; [`KdTree::id`] maps a position back to the
//! point's index in the slice the tree was built from.

use nalgebra::Vector3;

/// Ranges of at most this many points are scanned linearly.
const LEAF: usize = 8;

/// A static kd-tree over 3-D points.
#[derive(Debug, Clone)]
pub struct KdTree {
    pts: Vec<Vector3<f64>>,
    ids: Vec<u32>,
    axis: Vec<u8>,
}

fn build(items: &mut [(Vector3<f64>, u32)], axis: &mut [u8]) {
    let n = items.len();
    if n <= LEAF {
        return;
    }
    let (mut lo, mut hi) = (items[0].0, items[0].0);
    for (p, _) in items.iter() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let ax = (hi - lo).imax();
    let mid = n / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[ax].total_cmp(&b.0[ax]));
    axis[mid] = ax as u8;
    let (il, ir) = items.split_at_mut(mid);
    let (al, ar) = axis.split_at_mut(mid);
    build(il, al);
    build(&mut ir[1..], &mut ar[1..]);
}

impl KdTree {
    /// Builds the tree over `pts` (copied). Points must be finite; at most `u32::MAX` of them.
    pub fn new(pts: &[Vector3<f64>]) -> Self {
        let mut items: Vec<(Vector3<f64>, u32)> = pts.iter().enumerate().map(|(i, p)| (*p, i as u32)).collect();
        let mut axis = vec![0u8; items.len()];
        build(&mut items, &mut axis);
        Self { pts: items.iter().map(|x| x.0).collect(), ids: items.iter().map(|x| x.1).collect(), axis }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The point at tree position `pos`.
    pub fn point(&self, pos: usize) -> &Vector3<f64> {
        &self.pts[pos]
    }

    /// The index, in the slice given to [`KdTree::new`], of the point at tree position `pos`.
    pub fn id(&self, pos: usize) -> usize {
        self.ids[pos] as usize
    }

    /// The nearest point strictly closer than `sqrt(max_d2)`: (tree position, squared distance).
    pub fn nearest(&self, q: &Vector3<f64>, max_d2: f64) -> Option<(usize, f64)> {
        let mut best = (usize::MAX, max_d2);
        self.nn(q, 0, self.pts.len(), &mut best);
        (best.0 != usize::MAX).then_some(best)
    }

    fn nn(&self, q: &Vector3<f64>, lo: usize, hi: usize, best: &mut (usize, f64)) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d = (self.pts[i] - q).norm_squared();
                if d < best.1 {
                    *best = (i, d);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let p = &self.pts[mid];
        let d = (p - q).norm_squared();
        if d < best.1 {
            *best = (mid, d);
        }
        let ax = self.axis[mid] as usize;
        let diff = q[ax] - p[ax];
        let (first, second) = if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.nn(q, first.0, first.1, best);
        if diff * diff < best.1 {
            self.nn(q, second.0, second.1, best);
        }
    }

    /// The `k` nearest points into `out` as (squared distance, tree position), ascending by
    /// distance (fewer when the tree holds fewer than `k`). `out` is cleared first.
    pub fn knn(&self, q: &Vector3<f64>, k: usize, out: &mut Vec<(f64, usize)>) {
        out.clear();
        if k > 0 {
            self.knn_rec(q, k, 0, self.pts.len(), out);
        }
    }

    fn knn_push(out: &mut Vec<(f64, usize)>, k: usize, d: f64, i: usize) {
        if out.len() < k || d < out[k - 1].0 {
            let pos = out.partition_point(|e| e.0 <= d);
            out.insert(pos, (d, i));
            out.truncate(k);
        }
    }

    fn knn_rec(&self, q: &Vector3<f64>, k: usize, lo: usize, hi: usize, out: &mut Vec<(f64, usize)>) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                Self::knn_push(out, k, (self.pts[i] - q).norm_squared(), i);
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let p = &self.pts[mid];
        Self::knn_push(out, k, (p - q).norm_squared(), mid);
        let ax = self.axis[mid] as usize;
        let diff = q[ax] - p[ax];
        let (first, second) = if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.knn_rec(q, k, first.0, first.1, out);
        if out.len() < k || diff * diff < out[k - 1].0 {
            self.knn_rec(q, k, second.0, second.1, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic scatter (no RNG dependency needed): a low-discrepancy sequence.
    fn scatter(n: usize, offset: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 + offset;
                Vector3::new(
                    (t * 0.754_877_666).fract() * 10.0 - 5.0,
                    (t * 0.569_840_291).fract() * 10.0 - 5.0,
                    (t * 0.362_437_385).fract() * 2.0 - 1.0,
                )
            })
            .collect()
    }

    #[test]
    fn nearest_and_knn_match_brute_force() {
        let pts = scatter(2000, 0.5);
        let tree = KdTree::new(&pts);
        assert_eq!(tree.len(), 2000);
        let mut nb = Vec::new();
        for q in scatter(200, 0.123).iter().map(|q| q * 1.2) {
            let mut d: Vec<f64> = pts.iter().map(|p| (p - q).norm_squared()).collect();
            d.sort_by(f64::total_cmp);
            match tree.nearest(&q, 1.0) {
                Some((j, dj)) => {
                    assert!(dj == d[0] && (tree.point(j) - q).norm_squared() == dj);
                    assert_eq!(pts[tree.id(j)], *tree.point(j));
                }
                None => assert!(d[0] >= 1.0),
            }
            tree.knn(&q, 7, &mut nb);
            let got: Vec<f64> = nb.iter().map(|x| x.0).collect();
            assert_eq!(got, d[..7].to_vec());
        }
    }

    #[test]
    fn small_and_empty_trees() {
        let empty = KdTree::new(&[]);
        assert!(empty.is_empty() && empty.nearest(&Vector3::zeros(), f64::INFINITY).is_none());
        let three = KdTree::new(&scatter(3, 0.0));
        let mut nb = Vec::new();
        three.knn(&Vector3::zeros(), 10, &mut nb);
        assert_eq!(nb.len(), 3);
        assert!(nb.windows(2).all(|w| w[0].0 <= w[1].0));
    }
}
