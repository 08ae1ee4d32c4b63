//! A cloud whose nodes move a little between evaluations (adaptation, advection): the
//! neighbour lists are built with a skin and reused until some node has moved by more
//! than half the skin (Verlet lists).
//!
//! Lists built at radius 2h + skin contain every pair closer than 2h as long as no node
//! has moved more than skin/2 since the build: |x_i − x_j| < 2h implies
//! |x_i⁰ − x_j⁰| < 2h + 2 max_k |x_k − x_k⁰| ≤ 2h + skin. Pairs beyond the support add
//! nothing (W = ∇W = 0 there) and are not counted as neighbours.
//!
//! For the families the symmetric pair passes evaluate (SPH, R0, R1, Adami) on clouds a
//! cell grid suits, every evaluation goes by the pair passes from the positions instead
//! ([`crate::pairs`]): they measured as fast as the reused lists (10⁵ nodes: 11 ms
//! against 13 ms for ∇^{SPH*}1) and need no rebuilds.

use crate::api::{in_input_order, CloudState, Volumes};
use crate::error::{CoreError, Result};
use crate::gradient::Family;
use crate::kernel::Kernel;
use crate::neighbours::{dist_sq, gather_by, TreeNeighbours};
use rayon::prelude::*;

struct Built<const D: usize> {
    lists: TreeNeighbours<D>,
    /// The inverse of `lists.perm`, for the results of every evaluation.
    inverse: Vec<u32>,
    surface: Vec<[f64; D]>,
    volumes: Option<Vec<f64>>,
}

/// The reusable state of a moving cloud.
pub struct MovingCloud<const D: usize> {
    kernel: Kernel,
    family: Family,
    max_condition: f64,
    skin: f64,
    surface: Vec<[f64; D]>,
    volumes: Option<Vec<f64>>,
    built: Option<Built<D>>,
    /// Number of neighbour-list builds so far.
    pub builds: usize,
    /// Evaluate by the pair passes where they apply (the default; false: always lists).
    pub pair_passes: bool,
}

impl<const D: usize> MovingCloud<D> {
    /// `surface` (Γ, input order), the operator and the skin (a length ≥ 0).
    pub fn new(
        surface: Vec<[f64; D]>,
        kernel: Kernel,
        family: Family,
        volumes: Volumes<'_>,
        skin: f64,
        max_condition: f64,
    ) -> Result<Self> {
        if !(skin.is_finite() && skin >= 0.0) {
            return Err(CoreError::InvalidArgument {
                argument: "skin",
                message: format!("must be finite and ≥ 0, got {skin}"),
            });
        }
        let volumes = match volumes {
            Volumes::Shepard => None,
            Volumes::Given(v) => Some(v.to_vec()),
        };
        Ok(Self {
            kernel,
            family,
            max_condition,
            skin,
            surface,
            volumes,
            built: None,
            builds: 0,
            pair_passes: true,
        })
    }

    /// ∇*1, the volumes and the closest pair distance at `points` (input order).
    pub fn state(&mut self, points: &[[f64; D]]) -> Result<CloudState> {
        if points.len() != self.surface.len() {
            return Err(CoreError::InvalidArgument {
                argument: "points",
                message: format!(
                    "expected {} points, got {}",
                    self.surface.len(),
                    points.len()
                ),
            });
        }
        if self.pair_passes {
            let volumes = match &self.volumes {
                None => Volumes::Shepard,
                Some(v) => Volumes::Given(v),
            };
            if let Some(state) = crate::api::grid_pipeline::<D>(
                points.as_flattened(),
                self.surface.as_flattened(),
                &self.kernel,
                self.family,
                volumes,
                self.max_condition,
                true,
            ) {
                return state;
            }
        }
        let current = match &self.built {
            Some(b) if self.still_valid(b, points) => b.lists.to_tree_order(points, 1),
            _ => {
                let lists = TreeNeighbours::<D>::new(points, self.kernel.support() + self.skin)?;
                let surface = lists.to_tree_order(&self.surface, 1);
                let volumes = self.volumes.as_ref().map(|v| lists.to_tree_order(v, 1));
                let current = lists.points.clone();
                self.built = Some(Built {
                    inverse: lists.inverse_perm(),
                    lists,
                    surface,
                    volumes,
                });
                self.builds += 1;
                current
            }
        };
        let built = self.built.as_ref().expect("built above");
        let nbrs = built.lists.csr.view();
        let perm = &built.lists.perm;
        let (volumes, min_pair_distance) = match &built.volumes {
            None => crate::volumes::shepard_and_closest::<D>(&current, nbrs, &self.kernel)
                .map_err(|e| in_input_order(e, perm))?,
            Some(v) => (
                v.clone(),
                crate::volumes::min_pair_distance::<D>(&current, nbrs),
            ),
        };
        let g = by_family::<D>(
            &current,
            nbrs,
            &self.kernel,
            &volumes,
            &built.surface,
            self.family,
            self.max_condition,
        )
        .map_err(|e| in_input_order(e, perm))?;
        Ok(CloudState {
            // (the results back in input order: gathered by the inverse permutation)
            defect: gather_by(&built.inverse, g.as_flattened(), D),
            volumes: gather_by(&built.inverse, &volumes, 1),
            min_pair_distance,
        })
    }

    fn still_valid(&self, built: &Built<D>, points: &[[f64; D]]) -> bool {
        let reference = &built.lists.points;
        let perm = &built.lists.perm;
        let worst = perm
            .par_iter()
            .zip(reference.par_iter())
            .map(|(&o, x0)| dist_sq(&points[o as usize], x0))
            .reduce(|| 0.0, f64::max);
        2.0 * worst.sqrt() <= 0.999 * self.skin
    }
}

/// The defect with the node matrices of `family` (P = D + 1 for MLS).
fn by_family<const D: usize>(
    points: &[[f64; D]],
    nbrs: crate::csr::CsrRef<'_>,
    kernel: &Kernel,
    volumes: &[f64],
    surface: &[[f64; D]],
    family: Family,
    max_condition: f64,
) -> Result<Vec<[f64; D]>> {
    match D {
        2 => {
            let (p, s) = (cast::<D, 2>(points), cast::<D, 2>(surface));
            let g = crate::defect::defect_of_family::<2, 3>(
                p,
                nbrs,
                kernel,
                volumes,
                s,
                family,
                max_condition,
            )?;
            Ok(recast::<2, D>(g))
        }
        _ => {
            let (p, s) = (cast::<D, 3>(points), cast::<D, 3>(surface));
            let g = crate::defect::defect_of_family::<3, 4>(
                p,
                nbrs,
                kernel,
                volumes,
                s,
                family,
                max_condition,
            )?;
            Ok(recast::<3, D>(g))
        }
    }
}

fn cast<const A: usize, const B: usize>(values: &[[f64; A]]) -> &[[f64; B]] {
    assert_eq!(A, B);
    values.as_flattened().as_chunks::<B>().0
}

fn recast<const A: usize, const B: usize>(values: Vec<[f64; A]>) -> Vec<[f64; B]> {
    assert_eq!(A, B);
    values.as_flattened().as_chunks::<B>().0.to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::KernelKind;
    use crate::renormalisation::DEFAULT_MAX_CONDITION;
    use crate::testing::Lcg;

    #[test]
    fn reused_lists_give_the_fresh_result_and_rebuild_when_needed() {
        let mut rng = Lcg::new(4);
        let m = 30;
        let mut points: Vec<[f64; 2]> = (0..m * m)
            .map(|k| {
                [
                    ((k % m) as f64 + 0.5 + 0.5 * (rng.uniform() - 0.5)) / m as f64,
                    ((k / m) as f64 + 0.5 + 0.5 * (rng.uniform() - 0.5)) / m as f64,
                ]
            })
            .collect();
        let h = 1.3 / m as f64;
        let kernel = Kernel::new(KernelKind::WendlandC2, h, 2).unwrap();
        let surface = vec![[0.0; 2]; points.len()];
        for family in [Family::Sph, Family::R1, Family::Mls] {
            let mut moving = MovingCloud::new(
                surface.clone(),
                kernel,
                family,
                Volumes::Shepard,
                0.3 * h,
                DEFAULT_MAX_CONDITION,
            )
            .unwrap();
            // the lists themselves (by default SPH and R1 go by the pair passes)
            moving.pair_passes = false;
            for step in 0..12 {
                let state = moving.state(&points).unwrap();
                let flat: Vec<f64> = points.iter().flatten().copied().collect();
                let fresh = crate::api::cloud_state(
                    &flat,
                    2,
                    &vec![0.0; flat.len()],
                    &kernel,
                    family,
                    Volumes::Shepard,
                    DEFAULT_MAX_CONDITION,
                )
                .unwrap();
                let scale = fresh.defect.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
                let worst = state
                    .defect
                    .iter()
                    .zip(&fresh.defect)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(worst <= 1e-12 * scale, "{family:?} step {step}: {worst:e}");
                assert!((state.min_pair_distance - fresh.min_pair_distance).abs() < 1e-15);
                for p in points.iter_mut() {
                    p[0] += 0.02 * h * (rng.uniform() - 0.5);
                    p[1] += 0.02 * h * (rng.uniform() - 0.5);
                }
            }
            assert!(
                moving.builds >= 1 && moving.builds < 12,
                "{} builds",
                moving.builds
            );
        }
    }
}
