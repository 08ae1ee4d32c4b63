//! Invariants of the operators, checked on seeded random clouds.

use crate::api::{self, Volumes};
use crate::csr::Csr;
use crate::error::CoreError;
use crate::operators::families::Family;
use crate::operators::kernel::{Kernel, KernelKind};
use crate::operators::renormalisation::DEFAULT_MAX_CONDITION;
use crate::testing::Lcg;

const FAMILIES: [Family; 5] = Family::ALL;

/// The checked stencil of these arrays.
fn flat<'a>(
    points: &'a [f64],
    dim: usize,
    nbrs: crate::csr::CsrRef<'a>,
    kernel: &'a Kernel,
    volumes: &'a [f64],
) -> crate::error::Result<api::StencilArrays<'a>> {
    api::StencilArrays::new(points, dim, nbrs, kernel, Some(volumes))
}

/// The checked stencil of these arrays, without volumes.
fn lists<'a>(
    points: &'a [f64],
    dim: usize,
    nbrs: crate::csr::CsrRef<'a>,
    kernel: &'a Kernel,
) -> crate::error::Result<api::StencilArrays<'a>> {
    api::StencilArrays::new(points, dim, nbrs, kernel, None)
}

/// A jittered lattice of m^dim points in the unit box, spacing 1/m.
fn jittered(m: usize, dim: usize, seed: u64) -> Vec<f64> {
    let mut rng = Lcg::new(seed);
    let count = m.pow(dim as u32);
    let mut points = Vec::with_capacity(count * dim);
    for idx in 0..count {
        let mut r = idx;
        for _ in 0..dim {
            points.push(((r % m) as f64 + 0.5 + 0.6 * (rng.uniform() - 0.5)) / m as f64);
            r /= m;
        }
    }
    points
}

struct Setup {
    points: Vec<f64>,
    dim: usize,
    nbrs: Csr,
    kernel: Kernel,
    volumes: Vec<f64>,
}

fn setup(m: usize, dim: usize, seed: u64) -> Setup {
    let points = jittered(m, dim, seed);
    let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 / m as f64, dim).unwrap();
    let nbrs = api::neighbours(&points, dim, kernel.support()).unwrap();
    let volumes = lists(&points, dim, nbrs.view(), &kernel)
        .and_then(|st| api::shepard_volumes(&st))
        .unwrap();
    Setup {
        points,
        dim,
        nbrs,
        kernel,
        volumes,
    }
}

fn coefficients(s: &Setup, family: Family) -> (Vec<f64>, Vec<f64>) {
    let mats = flat(&s.points, s.dim, s.nbrs.view(), &s.kernel, &s.volumes)
        .and_then(|st| api::node_matrices(&st, family, DEFAULT_MAX_CONDITION))
        .unwrap();
    let a = flat(&s.points, s.dim, s.nbrs.view(), &s.kernel, &s.volumes)
        .and_then(|st| api::gradient_coefficients(&st, family, &mats))
        .unwrap();
    (a, mats)
}

/// ∇_i f = (1/V_i) Σ_j A_ij f_j.
fn apply(s: &Setup, a: &[f64], f: &[f64]) -> Vec<f64> {
    let d = s.dim;
    let mut out = vec![0.0; f.len() * d];
    for i in 0..f.len() {
        for (slot, &j) in (s.nbrs.offsets[i]..).zip(s.nbrs.row(i)) {
            for k in 0..d {
                out[i * d + k] += a[slot * d + k] * f[j as usize] / s.volumes[i];
            }
        }
    }
    out
}

#[test]
fn r1_and_mls_are_exact_for_linear_fields_and_sph_r0_are_not() {
    for dim in [2, 3] {
        let s = setup(if dim == 2 { 24 } else { 9 }, dim, 5);
        let n = s.points.len() / dim;
        let g = [0.7, -1.3, 2.1];
        let f: Vec<f64> = (0..n)
            .map(|i| 0.4 + (0..dim).map(|k| g[k] * s.points[i * dim + k]).sum::<f64>())
            .collect();
        for family in FAMILIES {
            let (a, _) = coefficients(&s, family);
            let grad = apply(&s, &a, &f);
            let worst = (0..n * dim)
                .map(|c| (grad[c] - g[c % dim]).abs())
                .fold(0.0, f64::max)
                / 2.1;
            match family.exact_degree() {
                Some(1) => assert!(
                    worst < 1e-12,
                    "{family:?} {dim}D: linear field error {worst:e}"
                ),
                _ => assert!(
                    worst > 1e-3,
                    "{family:?} {dim}D should not be linearly exact, error {worst:e}"
                ),
            }
        }
    }
}

#[test]
fn matrix_free_defect_equals_column_sums() {
    for dim in [2, 3] {
        let s = setup(if dim == 2 { 20 } else { 8 }, dim, 9);
        let n = s.points.len() / dim;
        let mut rng = Lcg::new(1);
        let surface: Vec<f64> = (0..n * dim)
            .map(|c| {
                if (c / dim) % 7 == 0 {
                    rng.uniform() - 0.5
                } else {
                    0.0
                }
            })
            .collect();
        for family in FAMILIES {
            let (a, mats) = coefficients(&s, family);
            let g = flat(&s.points, dim, s.nbrs.view(), &s.kernel, &s.volumes)
                .and_then(|st| api::defect(&st, &surface, family, &mats))
                .unwrap();
            let mut column = surface.clone();
            for i in 0..n {
                for (slot, &j) in (s.nbrs.offsets[i]..).zip(s.nbrs.row(i)) {
                    for k in 0..dim {
                        column[j as usize * dim + k] -= a[slot * dim + k];
                    }
                }
            }
            let scale = g.iter().map(|v| v.abs()).fold(0.0, f64::max);
            for c in 0..n * dim {
                let expect = column[c] / s.volumes[c / dim];
                assert!(
                    (g[c] - expect).abs() <= 1e-11 * scale,
                    "{family:?} {dim}D node {}: {} vs {expect}",
                    c / dim,
                    g[c]
                );
            }
        }
    }
}

#[test]
fn volume_weighted_defect_sums_to_the_boundary_sum_for_zero_row_sum_gradients() {
    let s = setup(18, 2, 4);
    let n = s.points.len() / 2;
    let mut rng = Lcg::new(8);
    let surface: Vec<f64> = (0..n * 2)
        .map(|c| {
            if (c / 2) % 5 == 0 {
                rng.uniform() - 0.5
            } else {
                0.0
            }
        })
        .collect();
    for family in [Family::R0, Family::R1, Family::Mls] {
        let (_, mats) = coefficients(&s, family);
        let g = flat(&s.points, 2, s.nbrs.view(), &s.kernel, &s.volumes)
            .and_then(|st| api::defect(&st, &surface, family, &mats))
            .unwrap();
        for k in 0..2 {
            let lhs: f64 = (0..n).map(|i| s.volumes[i] * g[i * 2 + k]).sum();
            let rhs: f64 = (0..n).map(|i| surface[i * 2 + k]).sum();
            let scale: f64 = (0..n).map(|i| (s.volumes[i] * g[i * 2 + k]).abs()).sum();
            assert!(
                (lhs - rhs).abs() < 1e-12 * scale,
                "{family:?}: Σ V ∇*1 = {lhs}, Σ Γ = {rhs}"
            );
        }
    }
}

#[test]
fn defect_from_positions_matches_the_stepwise_computation_and_is_reproducible() {
    for dim in [2, 3] {
        let s = setup(if dim == 2 { 30 } else { 10 }, dim, 2);
        let n = s.points.len() / dim;
        let surface = vec![0.0; n * dim];
        for family in FAMILIES {
            let (_, mats) = coefficients(&s, family);
            let stepwise = flat(&s.points, dim, s.nbrs.view(), &s.kernel, &s.volumes)
                .and_then(|st| api::defect(&st, &surface, family, &mats))
                .unwrap();
            let direct = api::defect_from_positions(
                &s.points,
                dim,
                &surface,
                &api::Operator {
                    kernel: &s.kernel,
                    family,
                    volumes: Volumes::Shepard,
                    max_condition: DEFAULT_MAX_CONDITION,
                },
            )
            .unwrap();
            let again = api::defect_from_positions(
                &s.points,
                dim,
                &surface,
                &api::Operator {
                    kernel: &s.kernel,
                    family,
                    volumes: Volumes::Shepard,
                    max_condition: DEFAULT_MAX_CONDITION,
                },
            )
            .unwrap();
            assert_eq!(direct, again, "{family:?}: not reproducible");
            let scale = stepwise.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let worst = stepwise
                .iter()
                .zip(&direct)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                worst <= 1e-12 * scale,
                "{family:?} {dim}D: {worst:e} vs scale {scale:e}"
            );
            let given = api::defect_from_positions(
                &s.points,
                dim,
                &surface,
                &api::Operator {
                    kernel: &s.kernel,
                    family,
                    volumes: Volumes::Given(&s.volumes),
                    max_condition: DEFAULT_MAX_CONDITION,
                },
            )
            .unwrap();
            let worst = stepwise
                .iter()
                .zip(&given)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-12 * scale);
        }
    }
}

#[test]
fn isolated_and_collinear_nodes_are_reported_by_index() {
    // node 3 is far from everybody: no neighbour but itself
    let mut points = jittered(10, 2, 3);
    points.extend_from_slice(&[5.0, 5.0]);
    let far = points.len() / 2 - 1;
    let kernel = Kernel::new(KernelKind::WendlandC2, 0.13, 2).unwrap();
    let nbrs = api::neighbours(&points, 2, kernel.support()).unwrap();
    let volumes = lists(&points, 2, nbrs.view(), &kernel)
        .and_then(|st| api::shepard_volumes(&st))
        .unwrap();
    for family in [Family::R1, Family::Mls] {
        match flat(&points, 2, nbrs.view(), &kernel, &volumes)
            .and_then(|st| api::node_matrices(&st, family, DEFAULT_MAX_CONDITION))
        {
            Err(CoreError::DegenerateNodes { nodes, first, .. }) => {
                assert_eq!(nodes, vec![far]);
                assert_eq!(first, far);
            }
            other => panic!("{family:?}: expected DegenerateNodes, got {other:?}"),
        }
        let surface = vec![0.0; points.len()];
        match api::defect_from_positions(
            &points,
            2,
            &surface,
            &api::Operator {
                kernel: &kernel,
                family,
                volumes: Volumes::Shepard,
                max_condition: DEFAULT_MAX_CONDITION,
            },
        ) {
            Err(CoreError::DegenerateNodes { nodes, first, .. }) => {
                assert_eq!((nodes, first), (vec![far], far))
            }
            other => panic!("{family:?}: expected DegenerateNodes, got {other:?}"),
        }
    }
    // collinear: all nodes on a line
    let line: Vec<f64> = (0..20).flat_map(|i| [i as f64 * 0.1, 0.5]).collect();
    let nbrs = api::neighbours(&line, 2, kernel.support()).unwrap();
    let volumes = lists(&line, 2, nbrs.view(), &kernel)
        .and_then(|st| api::shepard_volumes(&st))
        .unwrap();
    for family in [Family::R1, Family::Mls] {
        match flat(&line, 2, nbrs.view(), &kernel, &volumes)
            .and_then(|st| api::node_matrices(&st, family, DEFAULT_MAX_CONDITION))
        {
            Err(CoreError::DegenerateNodes { nodes, .. }) => assert_eq!(nodes.len(), 20),
            other => panic!("{family:?}: expected DegenerateNodes, got {other:?}"),
        }
    }
}

#[test]
fn bad_arrays_are_errors_not_panics() {
    let s = setup(6, 2, 1);
    let n = s.points.len() / 2;
    let surface = vec![0.0; n * 2];
    let short = &s.volumes[..n - 1];
    assert!(flat(&s.points, 2, s.nbrs.view(), &s.kernel, short)
        .and_then(|st| api::defect(&st, &surface, Family::Sph, &[]))
        .is_err());
    let mut bad_v = s.volumes.clone();
    bad_v[3] = -1.0;
    assert!(matches!(
        flat(&s.points, 2, s.nbrs.view(), &s.kernel, &bad_v).and_then(|st| api::defect(
            &st,
            &surface,
            Family::Sph,
            &[]
        )),
        Err(CoreError::InvalidArgument {
            argument: "volumes",
            ..
        })
    ));
    assert!(flat(&s.points, 2, s.nbrs.view(), &s.kernel, &s.volumes)
        .and_then(|st| api::defect(&st, &surface, Family::R1, &[]))
        .is_err());
    let mut bad_idx = s.nbrs.indices.clone();
    bad_idx[0] = n as u32 + 5;
    let view = crate::csr::CsrRef {
        offsets: &s.nbrs.offsets,
        indices: &bad_idx,
    };
    assert!(flat(&s.points, 2, view, &s.kernel, &s.volumes)
        .and_then(|st| api::defect(&st, &surface, Family::Sph, &[]))
        .is_err());
    let k3 = Kernel::new(KernelKind::WendlandC2, 0.2, 3).unwrap();
    assert!(api::defect_from_positions(
        &s.points,
        2,
        &surface,
        &api::Operator {
            kernel: &k3,
            family: Family::Sph,
            volumes: Volumes::Shepard,
            max_condition: 1e10
        }
    )
    .is_err());
}

/// The points of `s` as `[f64; D]` rows.
fn rows<const D: usize>(s: &Setup) -> Vec<[f64; D]> {
    s.points
        .chunks_exact(D)
        .map(|c| std::array::from_fn(|k| c[k]))
        .collect()
}

fn bits<const D: usize>(values: &[[f64; D]]) -> Vec<u64> {
    values.iter().flatten().map(|v| v.to_bits()).collect()
}

/// Every accelerated build this CPU runs gives the portable build's bits: the defect
/// of every family (with Γ on some nodes), the Shepard volumes and closest pair, and
/// the R1 moments B_i⁻¹ of every row.
fn every_build_gives_the_portable_bits<const D: usize, const P: usize>(m: usize) {
    use crate::simd::Simd;
    let s = setup(m, D, 17);
    let points = rows::<D>(&s);
    let n = points.len();
    let mut rng = Lcg::new(5);
    let surface: Vec<[f64; D]> = (0..n)
        .map(|i| std::array::from_fn(|_| if i % 7 == 0 { rng.uniform() - 0.5 } else { 0.0 }))
        .collect();
    let builds = Simd::available();
    for family in Family::ALL {
        let mats = crate::operators::renormalisation::node_matrices::<D, P>(
            &crate::operators::Stencil {
                points: &points,
                nbrs: s.nbrs.view(),
                kernel: &s.kernel,
                volumes: &s.volumes,
            },
            family,
            DEFAULT_MAX_CONDITION,
        )
        .unwrap();
        let defect_in = |simd| {
            crate::operators::defect::defect_in::<D, P>(
                simd,
                &crate::operators::Stencil {
                    points: &points,
                    nbrs: s.nbrs.view(),
                    kernel: &s.kernel,
                    volumes: &s.volumes,
                },
                &surface,
                family,
                &mats,
            )
        };
        let portable = bits(&defect_in(Simd::PORTABLE));
        for &simd in &builds {
            assert_eq!(bits(&defect_in(simd)), portable, "{D}D {family:?} {simd:?}");
        }
    }
    let volumes_in = |simd| {
        crate::operators::volumes::shepard_and_closest_in(simd, &points, s.nbrs.view(), &s.kernel)
            .unwrap()
    };
    let (portable, closest) = volumes_in(Simd::PORTABLE);
    for &simd in &builds {
        let (v, c) = volumes_in(simd);
        assert_eq!(
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            portable.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "{D}D {simd:?}"
        );
        assert_eq!(c.to_bits(), closest.to_bits());
    }
    for i in 0..n {
        let row = s.nbrs.view().row(i);
        let moment = |simd| {
            crate::operators::renormalisation::r1_moment_in(
                simd, &points, row, i, &s.kernel, &s.volumes,
            )
        };
        let (portable, count) = moment(Simd::PORTABLE);
        for &simd in &builds {
            let (b, c) = moment(simd);
            assert_eq!(c, count);
            assert!(
                b.iter()
                    .zip(portable.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{D}D row {i} {simd:?}"
            );
        }
    }
}

#[test]
fn every_accelerated_build_gives_the_portable_bits() {
    every_build_gives_the_portable_bits::<2, 3>(23);
    every_build_gives_the_portable_bits::<3, 4>(9);
}

/// Σ_j a^d_ij (x_j − x_i)^p for the exponents p (|p| ≤ 2) at node i, over the stored
/// pairs of row i (`mirror`: read column i instead, Σ_j a^d_ji (x_j − x_i)^p).
fn moment(s: &Setup, a: &[f64], i: usize, d: usize, p: &[usize], mirror: Option<&[usize]>) -> f64 {
    let dim = s.dim;
    let x = |k: usize| &s.points[k * dim..(k + 1) * dim];
    let mut sum = 0.0;
    for (slot, &j) in (s.nbrs.offsets[i]..).zip(s.nbrs.row(i)) {
        let j = j as usize;
        let value = match mirror {
            None => a[slot * dim + d],
            Some(m) => a[m[slot] * dim + d],
        };
        let mono: f64 = (0..dim)
            .map(|e| (x(j)[e] - x(i)[e]).powi(p[e] as i32))
            .product();
        sum += value * mono;
    }
    sum
}

#[test]
fn local_correction_meets_every_row_and_column_condition() {
    for (m, dim) in [(12, 2), (7, 3)] {
        let s = setup(m, dim, 11);
        let n = s.volumes.len();
        let surface = vec![0.0; n * dim];
        let constrained = vec![true; n];
        let stencil = flat(&s.points, dim, s.nbrs.view(), &s.kernel, &s.volumes).unwrap();
        let mirror = crate::corrections::local::transpose_slots(s.nbrs.view()).unwrap();
        let exponents: Vec<Vec<usize>> = (0..3usize.pow(dim as u32))
            .map(|k| (0..dim).map(|e| (k / 3usize.pow(e as u32)) % 3).collect())
            .filter(|p: &Vec<usize>| p.iter().sum::<usize>() <= 2)
            .collect();
        for family in [Family::Sph, Family::R1] {
            let (a, _) = coefficients(&s, family);
            let degrees = api::LocalDegrees {
                rows: 2,
                columns: api::Columns::Dual(1),
            };
            let (trial, test, _) =
                api::local_correction(&stencil, (&surface, &constrained), &a, degrees, 1e12)
                    .unwrap();
            for i in 0..n {
                let scale = s.volumes[i] / s.kernel.h();
                for d in 0..dim {
                    for p in &exponents {
                        let derivative = if p.iter().sum::<usize>() == 1 && p[d] == 1 {
                            s.volumes[i]
                        } else {
                            0.0
                        };
                        let row = moment(&s, &trial, i, d, p, None);
                        assert!(
                            (row - derivative).abs() <= 1e-10 * scale,
                            "{family:?} {dim}D row {i} d {d} p {p:?}: {row} vs {derivative}"
                        );
                        if p.iter().sum::<usize>() <= 1 {
                            // column i: Σ_j Â_ji (x_j − x_i)^p = −V_i ∂_d (x − x_i)^p
                            let column = moment(&s, &test, i, d, p, Some(&mirror));
                            assert!(
                                (column + derivative).abs() <= 1e-10 * scale,
                                "{family:?} {dim}D column {i} d {d} p {p:?}: {column}"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// The exponents p (one per axis) of the monomials of degree ≤ `degree` in `dim`
/// dimensions.
fn exponents_up_to(dim: usize, degree: usize) -> Vec<Vec<usize>> {
    let base = degree + 1;
    (0..base.pow(dim as u32))
        .map(|k| (0..dim).map(|e| (k / base.pow(e as u32)) % base).collect())
        .filter(|p: &Vec<usize>| p.iter().sum::<usize>() <= degree)
        .collect()
}

/// x^p at `x` and its Laplacian.
fn monomial_and_laplacian(x: &[f64], p: &[usize]) -> (f64, f64) {
    let value = x.iter().zip(p).map(|(&v, &k)| v.powi(k as i32)).product();
    let mut laplacian = 0.0;
    for e in 0..p.len() {
        if p[e] >= 2 {
            let mut term = (p[e] * (p[e] - 1)) as f64;
            for (f, (&v, &k)) in x.iter().zip(p).enumerate() {
                term *= v.powi(if f == e { k as i32 - 2 } else { k as i32 });
            }
            laplacian += term;
        }
    }
    (value, laplacian)
}

#[test]
fn laplacian_columns_make_every_row_of_k_exact_at_the_degree_reached() {
    for (m, dim) in [(12, 2), (10, 3)] {
        let s = setup(m, dim, 11);
        let n = s.volumes.len();
        let surface = vec![0.0; n * dim];
        // the nodes within one dx of the box's faces are the walls
        let lo: Vec<f64> = (0..dim)
            .map(|e| {
                (0..n)
                    .map(|i| s.points[i * dim + e])
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        let hi: Vec<f64> = (0..dim)
            .map(|e| {
                (0..n)
                    .map(|i| s.points[i * dim + e])
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        let dx = (hi[0] - lo[0]) / (m as f64 - 1.0);
        let constrained: Vec<bool> = (0..n)
            .map(|i| {
                (0..dim).all(|e| {
                    let x = s.points[i * dim + e];
                    x - lo[e] > 0.6 * dx && hi[e] - x > 0.6 * dx
                })
            })
            .collect();
        let stencil = flat(&s.points, dim, s.nbrs.view(), &s.kernel, &s.volumes).unwrap();
        let asked = crate::corrections::local::LaplacianDegrees {
            interior: 4,
            wall: 3,
            least: 2,
        };
        let degrees = api::LocalDegrees {
            rows: 1,
            columns: api::Columns::Laplacian(asked),
        };
        let (a, _) = coefficients(&s, Family::R1);
        let (trial, test, reached) =
            api::local_correction(&stencil, (&surface, &constrained), &a, degrees, 1e12).unwrap();
        let mirror = crate::corrections::local::transpose_slots(s.nbrs.view()).unwrap();
        let top: Vec<usize> = (0..n).filter(|&j| reached[j] == 4).collect();
        assert!(!top.is_empty(), "{dim}D: no column reached P4");
        for p in &exponents_up_to(dim, 4) {
            // g^d_i = V_i⁻¹ Σ_l A^d_il q(x_l), then (K q)_j = Σ_i Σ_d Â^d_ij g^d_i
            let q: Vec<f64> = (0..n)
                .map(|i| monomial_and_laplacian(&s.points[i * dim..(i + 1) * dim], p).0)
                .collect();
            let mut g = vec![0.0; n * dim];
            for i in 0..n {
                for (slot, &l) in s.nbrs.view().row(i).iter().enumerate() {
                    for d in 0..dim {
                        g[i * dim + d] += trial[(s.nbrs.offsets[i] + slot) * dim + d]
                            * q[l as usize]
                            / s.volumes[i];
                    }
                }
            }
            let degree = p.iter().sum::<usize>();
            for j in 0..n {
                if !constrained[j] || degree > reached[j] as usize {
                    continue;
                }
                let mut kq = 0.0;
                let mut size = 0.0;
                for (slot, &i) in s.nbrs.view().row(j).iter().enumerate() {
                    let stored = mirror[s.nbrs.offsets[j] + slot];
                    for d in 0..dim {
                        let term = test[stored * dim + d] * g[i as usize * dim + d];
                        kq += term;
                        size += term.abs();
                    }
                }
                let (_, laplacian) = monomial_and_laplacian(&s.points[j * dim..(j + 1) * dim], p);
                let expected = -s.volumes[j] * laplacian;
                let floor = 1e-12 * s.volumes[j] / (s.kernel.h() * s.kernel.h());
                assert!(
                    (kq - expected).abs() <= 1e-9 * (size + expected.abs()) + floor,
                    "{dim}D column {j} (degree {}) p {p:?}: (Kq)_j = {kq}, −V Δq = {expected}",
                    reached[j]
                );
            }
        }
        for j in 0..n {
            assert_eq!(reached[j] == 0, !constrained[j], "{dim}D node {j}");
        }
    }
}

#[test]
fn local_correction_names_the_nodes_without_a_fit() {
    let mut s = setup(10, 2, 5);
    // a far node: its own row and column hold itself alone
    s.points.extend_from_slice(&[5.0, 5.0]);
    s.nbrs = api::neighbours(&s.points, 2, s.kernel.support()).unwrap();
    s.volumes = lists(&s.points, 2, s.nbrs.view(), &s.kernel)
        .and_then(|st| api::shepard_volumes(&st))
        .unwrap();
    let n = s.volumes.len();
    let (surface, constrained) = (vec![0.0; 2 * n], vec![true; n]);
    let a = vec![0.0; s.nbrs.indices.len() * 2];
    let stencil = flat(&s.points, 2, s.nbrs.view(), &s.kernel, &s.volumes).unwrap();
    let degrees = api::LocalDegrees {
        rows: 2,
        columns: api::Columns::Dual(1),
    };
    match api::local_correction(&stencil, (&surface, &constrained), &a, degrees, 1e12) {
        Err(CoreError::DegenerateNodes { nodes, first, .. }) => {
            assert_eq!(first, n - 1);
            assert_eq!(nodes, vec![n - 1]);
        }
        other => panic!("expected DegenerateNodes, got {other:?}"),
    }
}

/// `nodal_diffusion_matrix` with trial = test = 0 and α = 1, i.e. H_s with fits of
/// degree 3 at the interior nodes and 2 at the `boundary` ones: (pattern, values, degrees).
fn fit_stabilisation_of(
    s: &Setup,
    boundary: &[bool],
) -> crate::error::Result<(Csr, Vec<f64>, Vec<u8>)> {
    let stencil = flat(&s.points, s.dim, s.nbrs.view(), &s.kernel, &s.volumes).unwrap();
    let zero = vec![0.0; s.nbrs.indices.len() * s.dim];
    let stabilisation = api::NodalStabilisation {
        alpha: 1.0,
        boundary,
        degrees: crate::corrections::local::FitDegrees {
            interior: 3,
            wall: 2,
        },
    };
    api::nodal_diffusion_matrix(&stencil, &zero, &zero, stabilisation, 1e12)
}

/// H_s of [`fit_stabilisation_of`] on a setup whose nodes within `band` of the box's
/// faces are its boundary: (dense H, degrees, boundary).
fn fit_stabilisation_dense(s: &Setup, band: f64) -> (Vec<f64>, Vec<u8>, Vec<bool>) {
    let (n, dim) = (s.volumes.len(), s.dim);
    let boundary: Vec<bool> = (0..n)
        .map(|i| {
            (0..dim).any(|e| {
                let x = s.points[i * dim + e];
                x < band || x > 1.0 - band
            })
        })
        .collect();
    let (pattern, values, degrees) = fit_stabilisation_of(s, &boundary).unwrap();
    let mut dense = vec![0.0; n * n];
    for k in 0..n {
        for slot in pattern.offsets[k]..pattern.offsets[k + 1] {
            dense[k * n + pattern.indices[slot] as usize] = values[slot];
        }
    }
    (dense, degrees, boundary)
}

#[test]
fn the_fit_stabilisation_vanishes_on_cubics_but_in_the_reach_of_the_walls() {
    for (m, dim) in [(12, 2), (9, 3)] {
        let s = setup(m, dim, 7);
        let n = s.volumes.len();
        let (h, degrees, boundary) = fit_stabilisation_dense(&s, 1.0 / m as f64);
        let scale = h.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        for k in 0..n {
            assert_eq!(
                degrees[k],
                if boundary[k] { 2 } else { 3 },
                "{dim}D node {k}"
            );
            for l in 0..n {
                assert!((h[k * n + l] - h[l * n + k]).abs() <= 1e-13 * scale);
            }
        }
        // rows that a boundary node's support holds see its quadratic fit
        let mut near_wall = vec![false; n];
        for i in (0..n).filter(|&i| boundary[i]) {
            for slot in s.nbrs.offsets[i]..s.nbrs.offsets[i + 1] {
                near_wall[s.nbrs.indices[slot] as usize] = true;
            }
        }
        assert!(
            near_wall.iter().any(|&w| !w),
            "{dim}D: no row away from the walls"
        );
        for p in &exponents_up_to(dim, 3) {
            let q: Vec<f64> = (0..n)
                .map(|i| monomial_and_laplacian(&s.points[i * dim..(i + 1) * dim], p).0)
                .collect();
            let cubic = p.iter().sum::<usize>() == 3;
            for k in (0..n).filter(|&k| !cubic || !near_wall[k]) {
                let hq: f64 = (0..n).map(|l| h[k * n + l] * q[l]).sum();
                assert!(hq.abs() <= 1e-10 * scale, "{dim}D {p:?} row {k}: {hq:e}");
            }
        }
    }
}

#[test]
fn a_wall_node_without_a_quadratic_fit_adds_no_stabilisation_term() {
    let mut s = setup(10, 2, 5);
    // a far node: its support holds itself alone
    s.points.extend_from_slice(&[5.0, 5.0]);
    s.nbrs = api::neighbours(&s.points, 2, s.kernel.support()).unwrap();
    s.volumes = lists(&s.points, 2, s.nbrs.view(), &s.kernel)
        .and_then(|st| api::shepard_volumes(&st))
        .unwrap();
    let n = s.volumes.len();
    // as a boundary node (x > 1 − band) it adds no term
    let (h, degrees, boundary) = fit_stabilisation_dense(&s, 0.1);
    assert!(boundary[n - 1]);
    assert_eq!(degrees[n - 1], 0);
    assert!((0..n).all(|l| h[(n - 1) * n + l] == 0.0));
    assert!(degrees[..n - 1].iter().all(|&k| k >= 2));
    // as an interior node it is an error naming it
    match fit_stabilisation_of(&s, &vec![false; n]) {
        Err(CoreError::DegenerateNodes { nodes, first, .. }) => {
            assert_eq!(first, n - 1);
            assert_eq!(nodes, vec![n - 1]);
        }
        other => panic!("expected DegenerateNodes, got {:?}", other.map(|_| ())),
    }
}
