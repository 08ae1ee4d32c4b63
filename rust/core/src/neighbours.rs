//! Fixed-radius neighbour search: all pairs (i, j) with |x_i − x_j| < radius.
//!
//! Convention: the test is strict, `d² < radius²`, with d² evaluated as
//! `Σ_k (x_i,k − x_j,k)²` summed over the axes in order, and radius² as `radius * radius`.
//! Every node is its own neighbour (d² = 0), duplicates are neighbours of each other, and
//! a pair exactly on the radius is not a pair. The relation is symmetric bit for bit.
//! The result is a CSR list: row i holds the neighbours of node i in increasing order
//! ([`neighbours`]), or in tree order for the internal pipelines ([`TreeNeighbours`]).

use rayon::prelude::*;

use crate::csr::Csr;
use crate::error::{CoreError, Result};
use crate::tree::KdTree;

/// Validates a search radius.
pub fn check_radius(radius: f64) -> Result<f64> {
    if radius.is_finite() && radius > 0.0 {
        Ok(radius * radius)
    } else {
        Err(CoreError::InvalidArgument {
            argument: "radius",
            message: format!("the search radius must be positive and finite, got {radius}"),
        })
    }
}

/// The squared distance as every search in this crate evaluates it.
#[inline(always)]
pub fn dist_sq<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        let t = a[k] - b[k];
        s += t * t;
    }
    s
}

/// A kd-tree and the neighbour lists of its points, both in tree order: row s of `csr`
/// lists the tree positions of the neighbours of the point at tree position s.
pub struct TreeNeighbours<const D: usize> {
    pub tree: KdTree<D>,
    pub csr: Csr,
}

impl<const D: usize> TreeNeighbours<D> {
    /// Builds the tree and searches every point's neighbours within `radius`.
    pub fn new(points: &[[f64; D]], radius: f64) -> Result<Self> {
        let radius_sq = check_radius(radius)?;
        if points.len() > u32::MAX as usize {
            return Err(CoreError::InvalidArgument {
                argument: "points",
                message: format!(
                    "at most {} points are supported, got {}",
                    u32::MAX,
                    points.len()
                ),
            });
        }
        let tree = KdTree::build(points);
        let csr = search_tree_order(&tree, radius_sq);
        Ok(Self { tree, csr })
    }

    /// Permutes a per-node array (`width` values per node) from input order to tree order.
    pub fn to_tree_order<T: Copy + Send + Sync>(&self, values: &[T], width: usize) -> Vec<T> {
        let perm = &self.tree.perm;
        let mut out = Vec::with_capacity(values.len());
        out.par_extend(perm.par_iter().flat_map_iter(|&o| {
            values[o as usize * width..(o as usize + 1) * width]
                .iter()
                .copied()
        }));
        out
    }

    /// Permutes a per-node array (`width` values per node) from tree order to input order.
    pub fn to_input_order<T: Copy + Send + Sync + Default>(
        &self,
        values: &[T],
        width: usize,
    ) -> Vec<T> {
        let mut out = vec![T::default(); values.len()];
        let inverse = self.inverse_perm();
        out.par_chunks_mut(width)
            .zip(inverse.par_iter())
            .for_each(|(dst, &s)| {
                dst.copy_from_slice(&values[s as usize * width..(s as usize + 1) * width])
            });
        out
    }

    /// `inverse[o]` is the tree position of the point of input index o.
    pub fn inverse_perm(&self) -> Vec<u32> {
        let mut inverse = vec![0u32; self.tree.perm.len()];
        for (s, &o) in self.tree.perm.iter().enumerate() {
            inverse[o as usize] = s as u32;
        }
        inverse
    }

    /// The neighbour lists in input order with increasing indices in every row.
    pub fn into_input_order(self) -> Csr {
        let perm = &self.tree.perm;
        let n = perm.len();
        let mut counts = vec![0usize; n];
        for s in 0..n {
            counts[perm[s] as usize] = self.csr.row_len(s);
        }
        let offsets = Csr::offsets_from_counts(&counts);
        let inverse = self.inverse_perm();
        let mut indices = vec![0u32; self.csr.indices.len()];
        Csr::par_rows_mut(&offsets, &mut indices, 1, |o, row| {
            let s = inverse[o] as usize;
            for (dst, &t) in row.iter_mut().zip(self.csr.row(s)) {
                *dst = perm[t as usize];
            }
            row.sort_unstable();
        });
        Csr { offsets, indices }
    }
}

/// Leaf-batched search: for each leaf, the leaves within reach of its box are found once,
/// then each of its points is tested against their points.
fn search_tree_order<const D: usize>(tree: &KdTree<D>, radius_sq: f64) -> Csr {
    let n = tree.points.len();
    let first_leaf = tree.first_leaf();
    let leaves: Vec<usize> = (first_leaf..first_leaf + tree.n_leaves()).collect();
    // Leaves are grouped into chunks so that each task writes one buffer.
    let chunk = (leaves.len() / (rayon::current_num_threads() * 16)).max(1);
    let parts: Vec<(Vec<usize>, Vec<u32>)> = leaves
        .par_chunks(chunk)
        .map(|group| {
            let mut counts = Vec::new();
            let mut found = Vec::new();
            let mut near = Vec::new();
            let mut scratch: Vec<u32> = Vec::new();
            for &leaf in group {
                near.clear();
                tree.leaves_near(&tree.bounds[leaf], radius_sq, &mut near);
                let reach: usize = near
                    .iter()
                    .map(|&c| tree.ranges[c].1 - tree.ranges[c].0)
                    .sum();
                if scratch.len() < reach {
                    scratch.resize(reach, 0);
                }
                let (s, e) = tree.ranges[leaf];
                for p in &tree.points[s..e] {
                    let mut len = 0usize;
                    for &other in &near {
                        if tree.bounds[other].point_gap_sq(p) >= radius_sq {
                            continue;
                        }
                        let (a, b) = tree.ranges[other];
                        for (t, q) in (a as u32..).zip(&tree.points[a..b]) {
                            // branch-free append: write, then advance when inside
                            scratch[len] = t;
                            len += (dist_sq(p, q) < radius_sq) as usize;
                        }
                    }
                    found.extend_from_slice(&scratch[..len]);
                    counts.push(len);
                }
            }
            (counts, found)
        })
        .collect();
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0usize);
    for (counts, _) in &parts {
        for &c in counts {
            offsets.push(offsets.last().unwrap() + c);
        }
    }
    let total = *offsets.last().unwrap();
    let mut indices = vec![0u32; total];
    let mut rest: &mut [u32] = &mut indices;
    let mut targets = Vec::with_capacity(parts.len());
    for (_, found) in &parts {
        let (head, tail) = rest.split_at_mut(found.len());
        targets.push(head);
        rest = tail;
    }
    targets
        .into_par_iter()
        .zip(parts.par_iter())
        .for_each(|(dst, (_, found))| dst.copy_from_slice(found));
    Csr { offsets, indices }
}

/// All neighbour lists of `points` (row-major, `dim` = 2 or 3 values per point) within
/// `radius`, in input order, each row sorted increasingly.
pub fn neighbours(points: &[f64], dim: usize, radius: f64) -> Result<Csr> {
    crate::error::check_finite("points", points, dim)?;
    match dim {
        2 => Ok(TreeNeighbours::new(crate::as_points::<2>(points)?, radius)?.into_input_order()),
        3 => Ok(TreeNeighbours::new(crate::as_points::<3>(points)?, radius)?.into_input_order()),
        _ => Err(crate::bad_dim(dim)),
    }
}

/// The O(N²) oracle: the same pairs by a double loop (for tests and benchmarks).
pub fn brute_force_neighbours(points: &[f64], dim: usize, radius: f64) -> Result<Csr> {
    let radius_sq = check_radius(radius)?;
    let n = points.len() / dim;
    let rows: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let xi = &points[i * dim..(i + 1) * dim];
            (0..n)
                .filter(|&j| {
                    let xj = &points[j * dim..(j + 1) * dim];
                    let mut s = 0.0;
                    for k in 0..dim {
                        let t = xi[k] - xj[k];
                        s += t * t;
                    }
                    s < radius_sq
                })
                .map(|j| j as u32)
                .collect()
        })
        .collect();
    Ok(Csr::from_rows(&rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    fn assert_same(points: &[f64], dim: usize, radius: f64) {
        let fast = neighbours(points, dim, radius).unwrap();
        let slow = brute_force_neighbours(points, dim, radius).unwrap();
        assert_eq!(
            fast.offsets, slow.offsets,
            "row lengths differ (dim {dim}, radius {radius})"
        );
        assert_eq!(
            fast.indices, slow.indices,
            "neighbours differ (dim {dim}, radius {radius})"
        );
    }

    #[test]
    fn random_clouds_match_brute_force() {
        let mut rng = Lcg::new(7);
        for dim in [2, 3] {
            for &n in &[1usize, 2, 13, 100, 2000] {
                let points: Vec<f64> = (0..n * dim).map(|_| rng.uniform()).collect();
                for radius in [0.01, 0.07, 0.3, 2.0] {
                    assert_same(&points, dim, radius);
                }
            }
        }
    }

    #[test]
    fn clustered_and_duplicate_clouds_match_brute_force() {
        let mut rng = Lcg::new(11);
        for dim in [2, 3] {
            let mut points = Vec::new();
            // tight clusters of very different sizes, with exact duplicates
            for c in 0..20 {
                let centre: Vec<f64> = (0..dim).map(|_| rng.uniform()).collect();
                let spread = 10f64.powi(-(c % 6));
                for _ in 0..(5 + 40 * (c % 3)) {
                    for &x in &centre {
                        points.push(x + spread * (rng.uniform() - 0.5));
                    }
                }
                for _ in 0..3 {
                    points.extend_from_slice(&centre);
                }
            }
            let copy: Vec<f64> = points[..30 * dim].to_vec();
            points.extend_from_slice(&copy);
            for radius in [1e-7, 1e-3, 0.05, 0.2] {
                assert_same(&points, dim, radius);
            }
        }
    }

    #[test]
    fn pairs_on_the_radius_are_excluded_on_a_lattice() {
        // On an integer lattice with radius 1 the axis neighbours lie exactly on the radius.
        for dim in [2, 3] {
            let m = 9usize;
            let count = m.pow(dim as u32);
            let mut points = Vec::new();
            for idx in 0..count {
                let mut r = idx;
                for _ in 0..dim {
                    points.push((r % m) as f64 * 0.25);
                    r /= m;
                }
            }
            assert_same(&points, dim, 0.25);
            assert_same(&points, dim, 0.25 * 2f64.sqrt());
            assert_same(&points, dim, 0.5);
            let csr = neighbours(&points, dim, 0.25).unwrap();
            assert!(
                (0..count).all(|i| csr.row(i) == [i as u32]),
                "radius = spacing: only self pairs"
            );
        }
    }

    #[test]
    fn relation_is_symmetric_and_contains_self() {
        let mut rng = Lcg::new(3);
        let points: Vec<f64> = (0..3000 * 2).map(|_| rng.uniform()).collect();
        let csr = neighbours(&points, 2, 0.04).unwrap();
        for i in 0..3000 {
            assert!(csr.row(i).contains(&(i as u32)));
            for &j in csr.row(i) {
                assert!(csr.row(j as usize).binary_search(&(i as u32)).is_ok());
            }
        }
    }

    #[test]
    fn bad_radius_and_points_are_errors() {
        let points = vec![0.0, 0.0, 1.0, 1.0];
        assert!(neighbours(&points, 2, 0.0).is_err());
        assert!(neighbours(&points, 2, -1.0).is_err());
        assert!(neighbours(&points, 2, f64::NAN).is_err());
        assert!(matches!(
            neighbours(&[0.0, f64::NAN], 2, 1.0),
            Err(CoreError::NonFinite {
                node: 0,
                axis: 1,
                ..
            })
        ));
        assert!(neighbours(&points, 4, 1.0).is_err());
    }
}
