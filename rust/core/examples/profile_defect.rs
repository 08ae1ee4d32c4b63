//! Times the passes of ∇*1 from positions at 10^6 2D nodes:
//! `cargo run --release --example profile_defect [N]`; MODE=pairs (the pair-pass
//! stages), MODE=r1 (∇^{R1*}1 from positions alone), REPS=k repeats (default 3).
use compatcloud_core::neighbours::search::TreeNeighbours;
use compatcloud_core::operators::kernel::{Kernel, KernelKind};
use compatcloud_core::operators::renormalisation::{node_matrices, DEFAULT_MAX_CONDITION};
use compatcloud_core::Family;
use std::time::Instant;

mod common;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1_000_000);
    let (pts, dx) = common::jittered::<2>(n);
    let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 * dx, 2).unwrap();
    let surface = vec![[0.0; 2]; pts.len()];
    let mode = std::env::var("MODE").unwrap_or_default();
    for _ in 0..std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
    {
        if mode != "pairs" && mode != "r1" {
            let t = Instant::now();
            let tn = TreeNeighbours::new(&pts, kernel.support()).unwrap();
            let t_nb = t.elapsed().as_secs_f64();
            let p = &tn.points;
            let nb = tn.csr.view();
            let t = Instant::now();
            let v = compatcloud_core::operators::volumes::shepard_volumes(p, nb, &kernel).unwrap();
            let t_v = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let b = node_matrices::<2, 3>(
                &compatcloud_core::operators::Stencil {
                    points: p,
                    nbrs: nb,
                    kernel: &kernel,
                    volumes: &v,
                },
                Family::R1,
                DEFAULT_MAX_CONDITION,
            )
            .unwrap();
            let t_b = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let g = compatcloud_core::operators::defect::defect::<2, 3>(
                &compatcloud_core::operators::Stencil {
                    points: p,
                    nbrs: nb,
                    kernel: &kernel,
                    volumes: &v,
                },
                &surface,
                Family::R1,
                &b,
            );
            let t_g = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let out = tn.to_input_order(&g, 1);
            let t_o = t.elapsed().as_secs_f64();
            println!("neighbours {t_nb:.3}  volumes {t_v:.3}  B {t_b:.3}  defect {t_g:.3}  reorder {t_o:.3}  total {:.3} ({})", t_nb + t_v + t_b + t_g + t_o, out.len());
        }
        if mode == "lists" {
            continue;
        }
        if mode == "r1" {
            // ∇^{R1*}1 from positions alone, as the binding calls it
            let flat: Vec<f64> = pts.iter().flatten().copied().collect();
            let zeros = vec![0.0; flat.len()];
            let t = Instant::now();
            let g = compatcloud_core::api::defect_from_positions(
                &flat,
                2,
                &zeros,
                &compatcloud_core::api::Operator {
                    kernel: &kernel,
                    family: Family::R1,
                    volumes: compatcloud_core::api::Volumes::Shepard,
                    max_condition: DEFAULT_MAX_CONDITION,
                },
            )
            .unwrap();
            println!("R1 {:.4} s ({})", t.elapsed().as_secs_f64(), g.len());
            continue;
        }
        // the stages of the pair pipeline
        let t = Instant::now();
        let grid =
            compatcloud_core::neighbours::grid::CellGrid::build(&pts, kernel.support()).unwrap();
        let t_grid = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (pairs, _, _) = compatcloud_core::with_fixed_kernel!(&kernel, |k| grid.half_pairs(&k));
        let t_first = t.elapsed().as_secs_f64();
        println!(
            "grid {t_grid:.3}  first pass {t_first:.3} ({} pairs)",
            pairs.len()
        );
        let mut times = Vec::new();
        for family in [Family::Sph, Family::R1] {
            let t = Instant::now();
            compatcloud_core::with_fixed_kernel!(&kernel, |k| {
                compatcloud_core::operators::pairs::grid_state(
                    &grid,
                    &k,
                    &surface,
                    family,
                    None,
                    DEFAULT_MAX_CONDITION,
                )
            })
            .unwrap();
            times.push(t.elapsed().as_secs_f64());
        }
        println!("  state SPH {:.3}  R1 {:.3}", times[0], times[1]);
        // the whole pipeline as the binding calls it (the pair passes on this cloud)
        let flat: Vec<f64> = pts.iter().flatten().copied().collect();
        let zeros = vec![0.0; flat.len()];
        for family in [Family::R1, Family::Sph] {
            let t = Instant::now();
            let g = compatcloud_core::api::defect_from_positions(
                &flat,
                2,
                &zeros,
                &compatcloud_core::api::Operator {
                    kernel: &kernel,
                    family,
                    volumes: compatcloud_core::api::Volumes::Shepard,
                    max_condition: DEFAULT_MAX_CONDITION,
                },
            )
            .unwrap();
            println!(
                "  defect_from_positions {family:?}: {:.3} s ({})",
                t.elapsed().as_secs_f64(),
                g.len()
            );
        }
    }
}
