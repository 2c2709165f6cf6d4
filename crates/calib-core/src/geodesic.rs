//! Geodesic grid of directions (subdivided icosahedron) for coverage masks, in the spirit of
//! ArduPilot's compass calibrator (which uses the 80 faces of level 1).
//!
//! Cells are the triangular faces: level `L` has `20 * 4^L` faces of nearly equal area
//! (level 0: 20, level 1: 80, level 2: 320). A direction belongs to the cell whose (normalised)
//! face centroid is nearest, i.e. the spherical Voronoi cell of the centroids, which agrees with
//! "the face the direction passes through" except within a sliver along the edges.
use nalgebra::Vector3;

/// Highest subdivision level accepted (level 5 = 20480 cells; lookup is linear in the cells).
pub const MAX_LEVEL: u32 = 5;

/// A geodesic grid of unit directions.
#[derive(Clone, Debug)]
pub struct GeodesicGrid {
    level: u32,
    centers: Vec<Vector3<f64>>,
}

fn icosahedron() -> (Vec<Vector3<f64>>, Vec<[usize; 3]>) {
    let phi = 0.5 * (1.0 + 5f64.sqrt());
    let mut v = Vec::with_capacity(12);
    for &a in &[-1.0, 1.0] {
        for &b in &[-phi, phi] {
            v.push(Vector3::new(a, b, 0.0));
            v.push(Vector3::new(0.0, a, b));
            v.push(Vector3::new(b, 0.0, a));
        }
    }
    // faces = triples of mutually adjacent vertices (edge length 2 before normalisation)
    let adjacent = |i: usize, j: usize| ((v[i] - v[j]).norm() - 2.0).abs() < 1e-9;
    let mut faces = Vec::with_capacity(20);
    for i in 0..12 {
        for j in (i + 1)..12 {
            for k in (j + 1)..12 {
                if adjacent(i, j) && adjacent(j, k) && adjacent(i, k) {
                    faces.push([i, j, k]);
                }
            }
        }
    }
    (v.into_iter().map(|p| p.normalize()).collect(), faces)
}

impl GeodesicGrid {
    /// Grid at subdivision `level` (clamped to [`MAX_LEVEL`]).
    pub fn new(level: u32) -> Self {
        let level = level.min(MAX_LEVEL);
        let (v, faces) = icosahedron();
        let mut tris: Vec<[Vector3<f64>; 3]> = faces.iter().map(|f| [v[f[0]], v[f[1]], v[f[2]]]).collect();
        for _ in 0..level {
            let mut next = Vec::with_capacity(tris.len() * 4);
            for [a, b, c] in tris {
                let ab = (a + b).normalize();
                let bc = (b + c).normalize();
                let ca = (c + a).normalize();
                next.push([a, ab, ca]);
                next.push([ab, b, bc]);
                next.push([ca, bc, c]);
                next.push([ab, bc, ca]);
            }
            tris = next;
        }
        let centers = tris.iter().map(|[a, b, c]| (a + b + c).normalize()).collect();
        Self { level, centers }
    }

    /// Subdivision level.
    pub fn level(&self) -> u32 {
        self.level
    }

    /// Number of cells (`20 * 4^level`).
    pub fn num_cells(&self) -> usize {
        self.centers.len()
    }

    /// Unit centre direction of cell `i` (`None` if out of range).
    pub fn cell_center(&self, i: usize) -> Option<Vector3<f64>> {
        self.centers.get(i).copied()
    }

    /// Cell of a direction (any length); `None` for a zero or non-finite vector.
    pub fn nearest_cell(&self, dir: &Vector3<f64>) -> Option<usize> {
        let n = dir.norm();
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        let d = dir / n;
        let mut best = None;
        let mut best_dot = f64::NEG_INFINITY;
        for (i, c) in self.centers.iter().enumerate() {
            let dot = c.dot(&d);
            if dot > best_dot {
                best_dot = dot;
                best = Some(i);
            }
        }
        best
    }
}

/// Which cells of a [`GeodesicGrid`] have been hit, and how often.
#[derive(Clone, Debug)]
pub struct CoverageMask {
    grid: GeodesicGrid,
    hits: Vec<u32>,
}

impl CoverageMask {
    /// Empty mask over a grid of the given level.
    pub fn new(level: u32) -> Self {
        let grid = GeodesicGrid::new(level);
        let hits = vec![0; grid.num_cells()];
        Self { grid, hits }
    }

    /// Record a direction; returns its cell (`None` for a zero / non-finite vector).
    pub fn add(&mut self, dir: &Vector3<f64>) -> Option<usize> {
        let c = self.grid.nearest_cell(dir)?;
        self.hits[c] = self.hits[c].saturating_add(1);
        Some(c)
    }

    /// Number of cells hit at least once.
    pub fn covered_cells(&self) -> usize {
        self.hits.iter().filter(|&&h| h > 0).count()
    }

    /// Fraction of cells hit, in `[0, 1]`.
    pub fn fraction(&self) -> f64 {
        self.covered_cells() as f64 / self.hits.len() as f64
    }

    /// Hit count per cell (index = cell id).
    pub fn hits(&self) -> &[u32] {
        &self.hits
    }

    /// The underlying grid.
    pub fn grid(&self) -> &GeodesicGrid {
        &self.grid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_counts_and_unit_centres() {
        for level in 0..=3 {
            let g = GeodesicGrid::new(level);
            assert_eq!(g.num_cells(), 20 * 4usize.pow(level));
            for i in 0..g.num_cells() {
                let c = g.cell_center(i).unwrap();
                assert!((c.norm() - 1.0).abs() < 1e-12);
                // a centre is its own nearest cell
                assert_eq!(g.nearest_cell(&(c * 3.0)), Some(i));
            }
        }
        assert!(GeodesicGrid::new(0).cell_center(20).is_none());
    }

    #[test]
    fn cells_are_nearly_equal_area() {
        // count a fine Fibonacci lattice per cell: areas of a level-1 icosphere differ by < 30 %
        let g = GeodesicGrid::new(1);
        let n = 40_000;
        let mut counts = vec![0usize; g.num_cells()];
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            counts[g.nearest_cell(&Vector3::new(r * t.cos(), r * t.sin(), z)).unwrap()] += 1;
        }
        let expect = n as f64 / 80.0;
        for c in counts {
            assert!((c as f64 / expect - 1.0).abs() < 0.3, "{c} vs {expect}");
        }
    }

    #[test]
    fn coverage_mask() {
        let mut m = CoverageMask::new(1);
        assert_eq!(m.fraction(), 0.0);
        assert!(m.add(&Vector3::zeros()).is_none());
        assert!(m.add(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
        let a = m.add(&Vector3::z()).unwrap();
        assert_eq!(m.add(&(Vector3::z() * 2.0)), Some(a));
        let b = m.add(&-Vector3::z()).unwrap();
        assert_ne!(a, b);
        assert_eq!(m.covered_cells(), 2);
        assert!((m.fraction() - 2.0 / 80.0).abs() < 1e-15);
        assert_eq!(m.hits()[a], 2);
        assert_eq!(m.grid().level(), 1);
    }
}
