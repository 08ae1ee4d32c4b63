//! The stages of ∇^{SPH*}1 from positions at 10^5 2D nodes, best of REPS (default 200):
//! `cargo run --release --example profile_sph [N]` (CLOUD=halton: a Halton cloud, else
//! a jittered lattice).
use compatcloud_core::operators::kernel::{Kernel, KernelKind};
use compatcloud_core::operators::renormalisation::DEFAULT_MAX_CONDITION;
use compatcloud_core::Family;

mod common;
use common::best_ms as best;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(100_000);
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let (pts, dx) = if std::env::var("CLOUD").as_deref() == Ok("halton") {
        let (pts, dx) = common::halton::<2>(n);
        // in grid order, as advect keeps its nodes (cell order)
        let grid = compatcloud_core::neighbours::grid::CellGrid::build(&pts, 2.6 * dx).unwrap();
        (grid.points, dx)
    } else {
        common::jittered::<2>(n)
    };
    let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 * dx, 2).unwrap();
    let surface = vec![[0.0; 2]; pts.len()];
    let grid = compatcloud_core::neighbours::grid::CellGrid::build(&pts, kernel.support()).unwrap();
    let t_grid = best(reps, || {
        std::hint::black_box(compatcloud_core::neighbours::grid::CellGrid::build(
            &pts,
            kernel.support(),
        ));
    });
    let t_first = best(reps, || {
        std::hint::black_box(compatcloud_core::with_fixed_kernel!(&kernel, |k| grid.half_pairs(&k)));
    });
    let t_state = best(reps, || {
        std::hint::black_box(compatcloud_core::with_fixed_kernel!(&kernel, |k| {
            compatcloud_core::operators::pairs::grid_state(
                &grid,
                &k,
                &surface,
                Family::Sph,
                None,
                DEFAULT_MAX_CONDITION,
            )
        }))
        .unwrap();
    });
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    let zeros = vec![0.0; flat.len()];
    let t_all = best(reps, || {
        std::hint::black_box(compatcloud_core::api::defect_from_positions(
            &flat,
            2,
            &zeros,
            &compatcloud_core::api::Operator {
                kernel: &kernel,
                family: Family::Sph,
                volumes: compatcloud_core::api::Volumes::Shepard,
                max_condition: DEFAULT_MAX_CONDITION,
            },
        ))
        .unwrap();
    });
    let operator = compatcloud_core::api::Operator {
        kernel: &kernel,
        family: Family::Sph,
        volumes: compatcloud_core::api::Volumes::Shepard,
        max_condition: DEFAULT_MAX_CONDITION,
    };
    let mut moving = compatcloud_core::motion::moving::MovingCloud::<2>::new(
        surface.clone(),
        &operator,
        0.4 * 1.3 * dx,
    )
    .unwrap();
    let movable = vec![true; pts.len()];
    let shift = compatcloud_core::motion::moving::Shift {
        scale: 1e-3,
        by_speed: false,
    };
    let field = compatcloud_core::motion::fields::Field::TaylorGreen { cells: 1.0 };
    let advection = compatcloud_core::motion::moving::Advection {
        field,
        shift,
        movable: &movable,
    };
    let t_rate = best(reps, || {
        std::hint::black_box(moving.rate(&pts, advection, None)).unwrap();
    });
    println!("N {n}: grid {t_grid:.3} ms  first pass {t_first:.3}  grid_state {t_state:.3} (after first {:.3})  defect_from_positions {t_all:.3} (beyond grid+state {:.3})  rate {t_rate:.3}",
        t_state - t_first, t_all - t_grid - t_state);
}
