//! Moving the nodes (theory §7): the capped, wall-respecting displacement of one step.
//!
//! A proposed displacement δ_i (for the first-order ALE flow δ_i = −τ V_i ∇*_i 1) is
//! applied to the movable nodes under three rules:
//! 1. its length is capped at `max_move · s_i`, s_i the local spacing;
//! 2. the node never comes closer to the walls than `min_gap` (nor closer than it
//!    already is, for a node that starts nearer): otherwise δ_i is halved, up to
//!    `HALVINGS` times, and the node stays put if that does not help;
//! 3. |δ_i| never exceeds the node's current distance to the walls, so the straight
//!    path stays inside the domain (by induction from an inside start).
//!
//! `wall_distance[i]` carries a lower bound of each node's distance to the walls from
//! step to step (exact below `probe`): after a move it decreases by at most |δ_i|, and
//! the exact distance is computed only where the bound falls below `probe`, and then
//! up to [`REFRESH`] · `probe`, so that a node is measured again only after it has moved
//! about `probe` in all (not at every step).

use rayon::prelude::*;

use crate::motion::walls::Walls;

/// How many times a displacement is halved before the node is left in place.
pub const HALVINGS: usize = 12;

/// Wall distances are measured exactly up to this many times `probe`.
pub const REFRESH: f64 = 2.0;

/// The parameters of a move.
#[derive(Clone, Copy, Debug)]
pub struct MoveRules {
    /// Cap of |δ_i| as a fraction of the local spacing s_i.
    pub max_move: f64,
    /// Smallest distance to the walls (absolute length).
    pub min_gap: f64,
    /// Distance below which the wall distance is recomputed exactly.
    pub probe: f64,
    /// How a long step near the walls is known to stay inside: `false` limits |δ_i| to
    /// the current wall distance (rule 3, cheap); `true` accepts a longer step when the
    /// new position is inside by crossing parity (for tangential motion along walls).
    pub parity: bool,
}

/// What a move did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MoveStats {
    /// Largest |δ_i| applied.
    pub max_displacement: f64,
    /// Nodes whose displacement was capped by rule 1.
    pub capped: usize,
    /// Nodes whose displacement was shortened or cancelled by the walls.
    pub held_back: usize,
}

fn add<const D: usize>(x: &[f64; D], d: &[f64; D]) -> [f64; D] {
    let mut y = *x;
    (0..D).for_each(|k| y[k] += d[k]);
    y
}

fn norm<const D: usize>(v: &[f64; D]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Nodes per parallel task of [`capped_move`].
const PER_TASK: usize = 4096;

/// Applies the proposed displacements under the rules; returns the new positions, the
/// new wall-distance bounds and the statistics. Fixed nodes do not move.
pub fn capped_move<const D: usize>(
    points: &[[f64; D]],
    movable: &[bool],
    proposed: &[[f64; D]],
    spacing: &[f64],
    walls: Option<&Walls<D>>,
    wall_distance: &[f64],
    rules: MoveRules,
) -> (Vec<[f64; D]>, Vec<f64>, MoveStats) {
    let n = points.len();
    let mut new_points = vec![[0.0; D]; n];
    let mut new_distance = vec![0.0; n];
    // each task writes its chunk of both outputs in place and returns its statistics
    // (combined by max and sums: the same in any order)
    let stats = new_points
        .par_chunks_mut(PER_TASK)
        .zip(new_distance.par_chunks_mut(PER_TASK))
        .enumerate()
        .map(|(c, (ys, ds))| {
            let mut stats = MoveStats::default();
            for (l, (y, d)) in ys.iter_mut().zip(ds.iter_mut()).enumerate() {
                let i = c * PER_TASK + l;
                let (moved, length, capped, held_back) = if movable[i] {
                    move_node(
                        &points[i],
                        proposed[i],
                        spacing[i],
                        walls,
                        wall_distance[i],
                        &rules,
                    )
                } else {
                    ((points[i], wall_distance[i]), 0.0, false, false)
                };
                (*y, *d) = moved;
                stats.max_displacement = stats.max_displacement.max(length);
                stats.capped += capped as usize;
                stats.held_back += held_back as usize;
            }
            stats
        })
        .reduce(MoveStats::default, |a, b| MoveStats {
            max_displacement: a.max_displacement.max(b.max_displacement),
            capped: a.capped + b.capped,
            held_back: a.held_back + b.held_back,
        });
    (new_points, new_distance, stats)
}

/// The move of one movable node at `x` under the rules: ((new position, new wall-distance
/// bound), |δ| applied, capped by rule 1, held back by the walls).
#[inline(always)]
fn move_node<const D: usize>(
    x: &[f64; D],
    mut delta: [f64; D],
    spacing: f64,
    walls: Option<&Walls<D>>,
    old: f64,
    rules: &MoveRules,
) -> (([f64; D], f64), f64, bool, bool) {
    let mut length = norm(&delta);
    let cap = rules.max_move * spacing;
    let capped = length > cap;
    if capped {
        let scale = cap / length;
        delta.iter_mut().for_each(|v| *v *= scale);
        length = cap;
    }
    let Some(walls) = walls else {
        return ((add(x, &delta), old), length, capped, false);
    };
    let floor = rules.min_gap.min(old);
    let mut held_back = false;
    for _ in 0..=HALVINGS {
        if length <= old || (rules.parity && walls.contains(&add(x, &delta))) {
            let y = add(x, &delta);
            // a bound first: the distance drops by at most |δ|
            let bound = old - length;
            let new = if bound >= rules.probe {
                bound
            } else {
                walls.distance_capped(&y, REFRESH * rules.probe)
            };
            if new >= floor {
                return ((y, new), length, capped, held_back);
            }
        }
        held_back = true;
        delta.iter_mut().for_each(|v| *v *= 0.5);
        length *= 0.5;
    }
    ((*x, old), 0.0, capped, true)
}

/// Lower bounds of the distance of every node to the walls (exact below
/// [`REFRESH`] · `probe`).
pub fn wall_distances<const D: usize>(
    points: &[[f64; D]],
    walls: &Walls<D>,
    probe: f64,
) -> Vec<f64> {
    points
        .par_iter()
        .map(|x| walls.distance_capped(x, REFRESH * probe))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square_walls() -> Walls<2> {
        let c = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        Walls::new((0..4).map(|k| [c[k], c[(k + 1) % 4]]).collect())
    }

    #[test]
    fn huge_steps_are_capped_and_never_leave_the_square() {
        let walls = unit_square_walls();
        let points = vec![[0.5, 0.5], [0.05, 0.5], [0.5, 0.99], [0.2, 0.2]];
        let movable = vec![true, true, true, false];
        let proposed = vec![[1e6, 0.0], [-1e6, 3.0], [0.0, 1e9], [5.0, 5.0]];
        let spacing = vec![0.1; 4];
        let rules = MoveRules {
            max_move: 0.5,
            min_gap: 0.02,
            probe: 0.3,
            parity: false,
        };
        let mut x = points.clone();
        let mut dist = wall_distances(&x, &walls, rules.probe);
        for _ in 0..200 {
            let (y, d, stats) = capped_move(
                &x,
                &movable,
                &proposed,
                &spacing,
                Some(&walls),
                &dist,
                rules,
            );
            assert!(stats.max_displacement <= 0.05 + 1e-15);
            x = y;
            dist = d;
            for (i, p) in x.iter().enumerate() {
                let exact = p[0].min(p[1]).min(1.0 - p[0]).min(1.0 - p[1]);
                assert!(
                    exact >= rules.min_gap.min(0.01) - 1e-15,
                    "node {i} at {p:?}"
                );
                assert!(
                    dist[i] <= exact + 1e-15,
                    "the bound must stay a lower bound"
                );
            }
        }
        assert_eq!(x[3], [0.2, 0.2], "fixed nodes stay");
        assert!(x[0][0] > 0.97 && x[0][0] < 0.99);
    }

    #[test]
    fn a_node_starting_too_close_may_only_move_away() {
        let walls = unit_square_walls();
        let points = vec![[0.001, 0.5]];
        let rules = MoveRules {
            max_move: 0.5,
            min_gap: 0.02,
            probe: 0.3,
            parity: false,
        };
        let dist = wall_distances(&points, &walls, rules.probe);
        let (y, _, _) = capped_move(
            &points,
            &[true],
            &[[-0.01, 0.0]],
            &[0.1],
            Some(&walls),
            &dist,
            rules,
        );
        assert_eq!(y[0], points[0]);
        // moving away is allowed, by steps no longer than the current distance (rule 3)
        let (y, _, _) = capped_move(
            &points,
            &[true],
            &[[0.01, 0.0]],
            &[0.1],
            Some(&walls),
            &dist,
            rules,
        );
        assert!(y[0][0] > 0.0015 && y[0][0] <= 0.002, "{y:?}");
    }
}
