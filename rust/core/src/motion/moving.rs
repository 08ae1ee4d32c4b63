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
//! ([`crate::operators::pairs`]): they are as fast as the reused lists and need no
//! rebuilds.

use crate::error::{CoreError, Result};
use crate::motion::fields::Field;
use crate::neighbours::grid::CellGrid;
use crate::neighbours::permutation::{
    gather_by, scatter_by_permutation, scatter_runs, SCATTER_RUN,
};
use crate::neighbours::search::TreeNeighbours;
use crate::operators::families::Family;
use crate::operators::from_positions::{
    grid_pipeline, grid_sums_of, in_input_order, CloudState, Operator, Volumes,
};
use crate::operators::kernel::Kernel;
use crate::operators::pairs::GridSums;
use crate::operators::stencil::Stencil;
use crate::points::{cast_dim, dist_sq, rows_of};
use rayon::prelude::*;

/// Nodes per parallel task of the per-node passes of [`MovingCloud::rate`].
const PER_TASK: usize = 4096;

/// The ALE velocity of an advection rate ([`MovingCloud::rate`]): c_i = scale ∇*_i 1
/// (the talk's ALE term and Adami's background pressure: scale = γ, a length²/time), or
/// with `by_speed` c_i = scale |v_i| ∇*_i 1 (Lind et al.'s Fickian shifting written as a
/// velocity: scale = A h, a length).
#[derive(Clone, Copy, Debug)]
pub struct Shift {
    pub scale: f64,
    pub by_speed: bool,
}

/// Where a stage of [`MovingCloud::rate`] is evaluated, y = x + dt·k, and what it
/// returns: the rate k_y there, or with `heun = Some(w)` the increment w·(k + k_y) (the
/// Heun step of RK2 for w = dt/2: x_new = x + (dt/2)(k₁ + k₂)).
#[derive(Clone, Copy, Debug)]
pub struct Offset<'a, const D: usize> {
    /// k, row by row (input order).
    pub k: &'a [[f64; D]],
    /// dt (units: time).
    pub dt: f64,
    /// The increment's weight w (units: time), or `None` for the rate itself.
    pub heun: Option<f64>,
}

/// The advection a rate is the velocity of: the built-in velocity field, the ALE shift
/// and which nodes move (`movable`, one flag per node; the others have rate 0).
#[derive(Clone, Copy, Debug)]
pub struct Advection<'a> {
    pub field: Field,
    pub shift: Shift,
    pub movable: &'a [bool],
}

impl Shift {
    /// Checks that the scale is finite.
    pub fn check(&self) -> Result<()> {
        check_finite_value("scale", self.scale)
    }
}

fn check_finite_value(argument: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        return Ok(());
    }
    Err(CoreError::InvalidArgument {
        argument,
        message: format!("must be finite, got {value}"),
    })
}

/// An advection rate and what it was made of ([`MovingCloud::rate_with_parts`]).
pub struct RateParts {
    /// dx/dt, row-major (N, D), input order (or the Heun increment, see [`Offset`]).
    pub rate: Vec<f64>,
    /// ∇*1 with the volumes and the closest pair distance at y.
    pub state: CloudState,
    /// c, row-major (N, D).
    pub shift: Vec<f64>,
}

/// A rate, with its parts when they were asked for.
struct Rate {
    rate: Vec<f64>,
    parts: Option<(CloudState, Vec<f64>)>,
}

fn check_count(argument: &'static str, got: usize, n: usize) -> Result<()> {
    if got == n {
        Ok(())
    } else {
        Err(CoreError::InvalidArgument {
            argument,
            message: format!("expected {n} nodes, got {got}"),
        })
    }
}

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
    pub fn new(surface: Vec<[f64; D]>, operator: &Operator<'_>, skin: f64) -> Result<Self> {
        operator.check(surface.len(), D)?;
        let Operator {
            kernel,
            family,
            volumes,
            max_condition,
        } = *operator;
        let kernel = *kernel;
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
        self.state_of(points, true)
    }

    /// dx/dt of an advection with the built-in `field` at y = `points` + dt·k for
    /// `offset` = Some(k, dt) (else y = `points`), input order:
    ///
    /// ```text
    /// k_i = v(y_i) − c_i on the `movable` nodes, 0 on the others,
    /// ```
    ///
    /// with the ALE velocity c_i of `shift` from ∇*1 at y (not evaluated when the shift's
    /// scale is 0: then k_i = v(y_i)). With `want_parts`, also ∇*1, the volumes and c at
    /// y (c on every node). With the offset's `heun` weight w, the increment w·(k + k_y)
    /// in place of the rate k_y. Each value is computed with the operations of
    /// `compatcloud.motion.advect`'s NumPy stages (y = x + dt·k, c = γ ∇*1 or (A h |v|) ∇*1,
    /// k = v − c, w·(k₁ + k₂)), so both give the same bits.
    pub fn rate(
        &mut self,
        points: &[[f64; D]],
        advection: Advection<'_>,
        offset: Option<Offset<'_, D>>,
    ) -> Result<Vec<f64>> {
        Ok(self.rate_of(points, advection, offset, false)?.rate)
    }

    /// [`Self::rate`] with what it is made of: ∇*1, the volumes and c at y (c on every
    /// node, also where the scale is 0).
    pub fn rate_with_parts(
        &mut self,
        points: &[[f64; D]],
        advection: Advection<'_>,
        offset: Option<Offset<'_, D>>,
    ) -> Result<RateParts> {
        let rate = self.rate_of(points, advection, offset, true)?;
        let (state, shift) = rate.parts.expect("asked for");
        Ok(RateParts {
            rate: rate.rate,
            state,
            shift,
        })
    }

    fn rate_of(
        &mut self,
        points: &[[f64; D]],
        advection: Advection<'_>,
        offset: Option<Offset<'_, D>>,
        want_parts: bool,
    ) -> Result<Rate> {
        let Advection {
            field,
            shift,
            movable,
        } = advection;
        shift.check()?;
        let n = self.surface.len();
        check_count("points", points.len(), n)?;
        check_count("movable", movable.len(), n)?;
        let moved: Vec<[f64; D]>;
        let at = match offset {
            None => points,
            Some(Offset { k, dt, heun }) => {
                check_count("offset", k.len(), n)?;
                check_finite_value("dt", dt)?;
                check_finite_value("heun", heun.unwrap_or(0.0))?;
                crate::error::check_finite("offset", k.as_flattened(), D)?;
                moved = points
                    .par_iter()
                    .with_min_len(PER_TASK)
                    .zip(k)
                    .map(|(x, k)| std::array::from_fn(|a| x[a] + dt * k[a]))
                    .collect();
                crate::error::check_finite("points + dt·offset", moved.as_flattened(), D)?;
                &moved
            }
        };
        let needs_state = shift.scale != 0.0 || want_parts;
        let heun = offset.and_then(|o| o.heun.map(|w| (o.k, w)));
        if needs_state && self.pair_passes {
            if let Some(found) = grid_sums_of::<D>(at.as_flattened(), &self.operator()) {
                let (grid, sums) = found?;
                return Ok(self.fused_rate(&grid, &sums, advection, heun, want_parts));
            }
        }
        let state = if needs_state {
            Some(self.state_of(at, want_parts)?)
        } else {
            None
        };
        let defect = state.as_ref().map(|s| s.defect.as_chunks::<D>().0);
        // one chunk of nodes from `first`: the field first (it vectorises), overwritten
        // by the rates; c kept in `kept` when asked for
        let chunk = |first: usize, out: &mut [[f64; D]], mut kept: Option<&mut [[f64; D]]>| {
            field.fill(&at[first..first + out.len()], out);
            for (l, o) in out.iter_mut().enumerate() {
                let i = first + l;
                let c = defect.map(|g| ale(shift, o, &g[i]));
                if let (Some(kept), Some(c)) = (kept.as_mut(), c) {
                    kept[l] = c;
                }
                let c = c.filter(|_| shift.scale != 0.0);
                *o = stage_rate(*o, c, movable[i], heun.map(|(k, w)| (&k[i], w)));
            }
        };
        let mut rate = vec![[0.0; D]; n];
        let mut c = want_parts.then(|| vec![[0.0; D]; n]);
        let chunks = rate.par_chunks_mut(PER_TASK).enumerate();
        match &mut c {
            Some(c) => chunks
                .zip(c.par_chunks_mut(PER_TASK))
                .for_each(|((k, out), kept)| chunk(k * PER_TASK, out, Some(kept))),
            None => chunks.for_each(|(k, out)| chunk(k * PER_TASK, out, None)),
        }
        Ok(Rate {
            rate: rate.into_flattened(),
            parts: state.zip(c.map(|c| c.into_flattened())),
        })
    }

    /// The operator to evaluate with; the volumes Shepard's, or the given ones (input
    /// order).
    fn operator(&self) -> Operator<'_> {
        Operator {
            kernel: &self.kernel,
            family: self.family,
            volumes: match &self.volumes {
                None => Volumes::Shepard,
                Some(v) => Volumes::Given(v),
            },
            max_condition: self.max_condition,
        }
    }

    /// The last pass of [`Self::rate`] on the pair sums of a cell grid, by the runs of
    /// [`scatter_runs`]: in grid order, ∇*1, c and the rate of each node computed where
    /// its row (input order) is written, the field evaluated on the run's points of the
    /// grid (the same bits as on the input's: they are copies). No ∇*1 array in between,
    /// unless `want_parts`.
    fn fused_rate(
        &self,
        grid: &CellGrid<D>,
        sums: &GridSums<D>,
        advection: Advection<'_>,
        heun: Option<(&[[f64; D]], f64)>,
        want_parts: bool,
    ) -> Rate {
        let Advection {
            field,
            shift,
            movable,
        } = advection;
        let perm = &grid.perm;
        let surface = &self.surface;
        // the rates (or increments) k, ∇*1 g and c of the run at grid positions
        // first.., input positions `run`
        let stage = |first: usize,
                     run: &[u32],
                     k: &mut [[f64; D]],
                     g: &mut [[f64; D]],
                     c: &mut [[f64; D]]| {
            let len = run.len();
            field.fill(&grid.points[first..first + len], k);
            sums.defect_of_run(first, run, surface, g);
            for (l, &o) in run.iter().enumerate() {
                let o = o as usize;
                c[l] = ale(shift, &k[l], &g[l]);
                let c = (shift.scale != 0.0).then_some(c[l]);
                k[l] = stage_rate(k[l], c, movable[o], heun.map(|(k, w)| (&k[o], w)));
            }
        };
        let zero = [0.0; D];
        let scratch = || ([zero; SCATTER_RUN], [zero; SCATTER_RUN]);
        if !want_parts {
            let rate = scatter_runs(perm, zero, |first, run, k: &mut [[f64; D]]| {
                let (mut g, mut c) = scratch();
                let len = run.len();
                stage(first, run, k, &mut g[..len], &mut c[..len]);
            });
            return Rate {
                rate: rate.into_flattened(),
                parts: None,
            };
        }
        let rows = scatter_runs(perm, [zero; 3], |first, run, out: &mut [[[f64; D]; 3]]| {
            let ((mut g, mut c), mut k) = (scratch(), [zero; SCATTER_RUN]);
            let len = run.len();
            stage(first, run, &mut k[..len], &mut g[..len], &mut c[..len]);
            for (l, out) in out.iter_mut().enumerate() {
                *out = [k[l], g[l], c[l]];
            }
        });
        let column = |m: usize| -> Vec<f64> { rows.iter().flat_map(|r| r[m]).collect() };
        let state = CloudState {
            defect: column(1),
            volumes: scatter_by_permutation(perm, &sums.volumes, 1),
            min_pair_distance: sums.min_pair_distance,
        };
        Rate {
            rate: column(0),
            parts: Some((state, column(2))),
        }
    }

    /// [`Self::state`], with the volumes only when `want_volumes` (else empty).
    fn state_of(&mut self, points: &[[f64; D]], want_volumes: bool) -> Result<CloudState> {
        check_count("points", points.len(), self.surface.len())?;
        if self.pair_passes {
            if let Some(state) = grid_pipeline::<D>(
                points.as_flattened(),
                self.surface.as_flattened(),
                &self.operator(),
                want_volumes,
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
            None => {
                crate::operators::volumes::shepard_and_closest::<D>(&current, nbrs, &self.kernel)
                    .map_err(|e| in_input_order(e, perm))?
            }
            Some(v) => (
                v.clone(),
                crate::operators::volumes::min_pair_distance::<D>(&current, nbrs),
            ),
        };
        let stencil = Stencil {
            points: &current,
            nbrs,
            kernel: &self.kernel,
            volumes: &volumes,
        };
        let g = by_family::<D>(&stencil, &built.surface, self.family, self.max_condition)
            .map_err(|e| in_input_order(e, perm))?;
        Ok(CloudState {
            // (the results back in input order: gathered by the inverse permutation)
            defect: gather_by(&built.inverse, g.as_flattened(), D),
            volumes: if want_volumes {
                gather_by(&built.inverse, &volumes, 1)
            } else {
                Vec::new()
            },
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

/// The ALE velocity c_i of `shift` from v(y_i) and ∇*_i 1 (see [`Shift`]).
#[inline(always)]
fn ale<const D: usize>(shift: Shift, v: &[f64; D], g: &[f64; D]) -> [f64; D] {
    let s = if shift.by_speed {
        shift.scale * v.iter().map(|a| a * a).sum::<f64>().sqrt()
    } else {
        shift.scale
    };
    std::array::from_fn(|a| s * g[a])
}

/// k_i = v(y_i) − c_i (v(y_i) when `c` is `None`: a zero scale) on a movable node, 0 on
/// the others; with `heun` = (k_x, w), the increment w·(k_x + k_i) instead.
#[inline(always)]
fn stage_rate<const D: usize>(
    v: [f64; D],
    c: Option<[f64; D]>,
    movable: bool,
    heun: Option<(&[f64; D], f64)>,
) -> [f64; D] {
    let o = if !movable {
        [0.0; D]
    } else if let Some(c) = c {
        std::array::from_fn(|a| v[a] - c[a])
    } else {
        v
    };
    match heun {
        Some((k, w)) => std::array::from_fn(|a| w * (k[a] + o[a])),
        None => o,
    }
}

/// The defect with the node matrices of `family` (P = D + 1 for MLS).
fn by_family<const D: usize>(
    stencil: &Stencil<'_, D>,
    surface: &[[f64; D]],
    family: Family,
    max_condition: f64,
) -> Result<Vec<[f64; D]>> {
    let Stencil {
        points,
        nbrs,
        kernel,
        volumes,
    } = *stencil;
    match D {
        2 => {
            let stencil = Stencil {
                points: cast_dim::<D, 2>(points),
                nbrs,
                kernel,
                volumes,
            };
            let s = cast_dim::<D, 2>(surface);
            let g = crate::operators::defect::defect_of_family::<2, 3>(
                &stencil,
                s,
                family,
                max_condition,
            )?;
            Ok(recast::<2, D>(g))
        }
        _ => {
            let stencil = Stencil {
                points: cast_dim::<D, 3>(points),
                nbrs,
                kernel,
                volumes,
            };
            let s = cast_dim::<D, 3>(surface);
            let g = crate::operators::defect::defect_of_family::<3, 4>(
                &stencil,
                s,
                family,
                max_condition,
            )?;
            Ok(recast::<3, D>(g))
        }
    }
}

fn recast<const A: usize, const B: usize>(values: Vec<[f64; A]>) -> Vec<[f64; B]> {
    assert_eq!(A, B);
    values.as_flattened().as_chunks::<B>().0.to_vec()
}

/// A [`MovingCloud`] of either dimension, its arrays flat (row-major, d values per
/// node): the state the binding holds.
pub enum MovingState {
    Two(MovingCloud<2>),
    Three(MovingCloud<3>),
}

/// Where a stage of [`MovingState::rate`] is evaluated: [`Offset`] with the rows of k
/// flat (N × d).
#[derive(Clone, Copy, Debug)]
pub struct FlatOffset<'a> {
    pub k: &'a [f64],
    pub dt: f64,
    pub heun: Option<f64>,
}

impl<'a> FlatOffset<'a> {
    fn of_dim<const D: usize>(self) -> Offset<'a, D> {
        Offset {
            k: self.k.as_chunks::<D>().0,
            dt: self.dt,
            heun: self.heun,
        }
    }
}

/// The points of a moving state: whole, finite and of its dimension.
fn moving_points<'a, const D: usize>(
    points: &'a [f64],
    argument: &'static str,
) -> Result<&'a [[f64; D]]> {
    let rows = rows_of::<D>(points, argument)?;
    crate::error::check_finite(argument, points, D)?;
    Ok(rows)
}

impl MovingState {
    /// The state of a cloud of `dim`-D nodes (2 or 3) with the wall terms `surface`
    /// (Γ, N × d, input order), the operator and the skin (see [`MovingCloud::new`]).
    pub fn new(surface: &[f64], dim: usize, operator: &Operator<'_>, skin: f64) -> Result<Self> {
        match dim {
            2 => Ok(Self::Two(MovingCloud::new(
                moving_points::<2>(surface, "surface")?.to_vec(),
                operator,
                skin,
            )?)),
            3 => Ok(Self::Three(MovingCloud::new(
                moving_points::<3>(surface, "surface")?.to_vec(),
                operator,
                skin,
            )?)),
            d => Err(crate::points::bad_dim(d)),
        }
    }

    /// The dimension d.
    pub fn dim(&self) -> usize {
        match self {
            Self::Two(_) => 2,
            Self::Three(_) => 3,
        }
    }

    /// How many times the neighbour lists were built.
    pub fn builds(&self) -> usize {
        match self {
            Self::Two(m) => m.builds,
            Self::Three(m) => m.builds,
        }
    }

    /// [`MovingCloud::state`] at `points` (N × d).
    pub fn state(&mut self, points: &[f64]) -> Result<CloudState> {
        match self {
            Self::Two(m) => m.state(moving_points::<2>(points, "points")?),
            Self::Three(m) => m.state(moving_points::<3>(points, "points")?),
        }
    }

    /// [`MovingCloud::rate`] at `points` (N × d), row-major.
    pub fn rate(
        &mut self,
        points: &[f64],
        advection: Advection<'_>,
        offset: Option<FlatOffset<'_>>,
    ) -> Result<Vec<f64>> {
        match self {
            Self::Two(m) => m.rate(
                moving_points::<2>(points, "points")?,
                advection,
                offset_of::<2>(offset)?,
            ),
            Self::Three(m) => m.rate(
                moving_points::<3>(points, "points")?,
                advection,
                offset_of::<3>(offset)?,
            ),
        }
    }

    /// [`MovingCloud::rate_with_parts`] at `points` (N × d), row-major.
    pub fn rate_with_parts(
        &mut self,
        points: &[f64],
        advection: Advection<'_>,
        offset: Option<FlatOffset<'_>>,
    ) -> Result<RateParts> {
        match self {
            Self::Two(m) => m.rate_with_parts(
                moving_points::<2>(points, "points")?,
                advection,
                offset_of::<2>(offset)?,
            ),
            Self::Three(m) => m.rate_with_parts(
                moving_points::<3>(points, "points")?,
                advection,
                offset_of::<3>(offset)?,
            ),
        }
    }
}

/// The typed offset, after checking that k holds whole rows (the rate checks that they
/// are finite).
fn offset_of<const D: usize>(offset: Option<FlatOffset<'_>>) -> Result<Option<Offset<'_, D>>> {
    match offset {
        None => Ok(None),
        Some(o) => {
            rows_of::<D>(o.k, "offset")?;
            Ok(Some(o.of_dim::<D>()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::kernel::KernelKind;
    use crate::operators::renormalisation::DEFAULT_MAX_CONDITION;
    use crate::testing::Lcg;

    fn operator(kernel: &Kernel, family: Family) -> Operator<'_> {
        Operator {
            kernel,
            family,
            volumes: Volumes::Shepard,
            max_condition: DEFAULT_MAX_CONDITION,
        }
    }

    fn stage(k: &[[f64; 2]], dt: f64) -> Offset<'_, 2> {
        Offset { k, dt, heun: None }
    }

    /// The fused stage against its parts: y = x + dt·k, v(y) from the field, ∇*1 from
    /// [`MovingCloud::state`], c and the rate assembled as the NumPy stages do.
    #[test]
    fn a_rate_is_its_parts_bit_for_bit() {
        let mut rng = Lcg::new(8);
        let m = 24;
        let points: Vec<[f64; 2]> = (0..m * m)
            .map(|k| {
                [
                    ((k % m) as f64 + 0.5 + 0.6 * (rng.uniform() - 0.5)) / m as f64,
                    ((k / m) as f64 + 0.5 + 0.6 * (rng.uniform() - 0.5)) / m as f64,
                ]
            })
            .collect();
        let offset: Vec<[f64; 2]> = (0..points.len())
            .map(|_| [rng.uniform() - 0.5, rng.uniform() - 0.5])
            .collect();
        let movable: Vec<bool> = (0..points.len()).map(|k| k % 7 != 0).collect();
        let h = 1.3 / m as f64;
        let kernel = Kernel::new(KernelKind::WendlandC2, h, 2).unwrap();
        let surface = vec![[0.0; 2]; points.len()];
        let field = Field::TaylorGreen { cells: 2.0 };
        let dt = 0.1 / m as f64;
        for (family, by_speed) in [(Family::Sph, false), (Family::R1, true)] {
            let mut moving =
                MovingCloud::new(surface.clone(), &operator(&kernel, family), 0.0).unwrap();
            let shift = Shift {
                scale: 0.01,
                by_speed,
            };
            let advection = Advection {
                field,
                shift,
                movable: &movable,
            };
            let at = |m: &mut MovingCloud<2>, o: Offset<'_, 2>| {
                m.rate(&points, advection, Some(o)).unwrap()
            };
            let rate = moving
                .rate_with_parts(&points, advection, Some(stage(&offset, dt)))
                .unwrap();
            let y: Vec<[f64; 2]> = points
                .iter()
                .zip(&offset)
                .map(|(x, k)| [x[0] + dt * k[0], x[1] + dt * k[1]])
                .collect();
            let state = moving.state(&y).unwrap();
            let (parts, c) = (&rate.state, &rate.shift);
            assert_eq!(parts.defect, state.defect);
            assert_eq!(parts.volumes, state.volumes);
            for i in 0..points.len() {
                let v = crate::motion::fields::taylor_green_2d(&[y[i]], 2.0)[0];
                let s = if by_speed {
                    0.01 * (v[0] * v[0] + v[1] * v[1]).sqrt()
                } else {
                    0.01
                };
                for a in 0..2 {
                    let want_c = s * state.defect[2 * i + a];
                    assert_eq!(c[2 * i + a], want_c);
                    let want = if movable[i] { v[a] - want_c } else { 0.0 };
                    assert_eq!(rate.rate[2 * i + a].to_bits(), want.to_bits(), "{i} {a}");
                }
            }
            // without the parts, the same rate; with scale 0, the field alone
            let plain = at(&mut moving, stage(&offset, dt));
            assert_eq!(plain, rate.rate);
            // with the Heun weight w, w·(k + rate) bit for bit
            let w = 0.5 * dt;
            let heun = Offset {
                heun: Some(w),
                ..stage(&offset, dt)
            };
            let increment = at(&mut moving, heun);
            for (l, (&got, &k)) in increment.iter().zip(&rate.rate).enumerate() {
                let want = w * (offset[l / 2][l % 2] + k);
                assert_eq!(got.to_bits(), want.to_bits(), "{l}");
            }
            let still = Shift {
                scale: 0.0,
                by_speed,
            };
            let bare = moving
                .rate(
                    &points,
                    Advection {
                        shift: still,
                        ..advection
                    },
                    None,
                )
                .unwrap();
            for i in 0..points.len() {
                let v = crate::motion::fields::taylor_green_2d(&[points[i]], 2.0)[0];
                let want = if movable[i] { v } else { [0.0; 2] };
                assert_eq!(bare[2 * i..2 * i + 2], want);
            }
            let short = Advection {
                movable: &movable[1..],
                ..advection
            };
            assert!(moving.rate(&points, short, None).is_err());
        }
    }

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
            let mut moving =
                MovingCloud::new(surface.clone(), &operator(&kernel, family), 0.3 * h).unwrap();
            // the lists themselves (by default SPH and R1 go by the pair passes)
            moving.pair_passes = false;
            for step in 0..12 {
                let state = moving.state(&points).unwrap();
                let flat: Vec<f64> = points.iter().flatten().copied().collect();
                let fresh = crate::api::cloud_state(
                    &flat,
                    2,
                    &vec![0.0; flat.len()],
                    &operator(&kernel, family),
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
