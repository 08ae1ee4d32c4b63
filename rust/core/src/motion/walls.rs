//! The discretised boundary ∂Ω_h as facets (segments in 2D, triangles in 3D) and the
//! distance from a point to it, for keeping moving nodes inside the domain.
//!
//! The facets sit in a kd-tree over their centroids; a distance query looks only at the
//! facets whose centroid lies within `cap + reach` of the point (`reach` is the largest
//! centroid-to-vertex distance), and reports `cap` when none is closer: the returned
//! value is min(distance, cap), a lower bound that is exact below the cap.

use crate::neighbours::tree::{Bounds, KdTree};

/// Facets with `D` vertices each, and the tree of their centroids.
pub struct Walls<const D: usize> {
    facets: Vec<[[f64; D]; D]>,
    tree: KdTree<D>,
    reach: f64,
}

impl<const D: usize> Walls<D> {
    /// Walls from facets given by their vertices.
    pub fn new(facets: Vec<[[f64; D]; D]>) -> Self {
        let centroids: Vec<[f64; D]> = facets.iter().map(centroid).collect();
        let reach = facets
            .iter()
            .zip(&centroids)
            .flat_map(|(f, c)| f.iter().map(move |v| crate::points::dist_sq(v, c).sqrt()))
            .fold(0.0, f64::max);
        let tree = KdTree::build(&centroids);
        // facets in tree order, so that a leaf's range indexes them directly
        let facets = tree.perm.iter().map(|&k| facets[k as usize]).collect();
        Self {
            facets,
            tree,
            reach,
        }
    }

    /// Number of facets.
    pub fn len(&self) -> usize {
        self.facets.len()
    }

    /// True when there is no facet.
    pub fn is_empty(&self) -> bool {
        self.facets.is_empty()
    }

    /// True when `x` is inside the closed boundary: crossing parity of a ray from `x`
    /// (along +x in 2D, along a fixed oblique direction in 3D) with the facets.
    /// Costs O(F); meant for the few nodes near the walls.
    pub fn contains(&self, x: &[f64; D]) -> bool {
        let mut inside = false;
        for f in &self.facets {
            if D == 2 {
                let (a, b) = (&f[0], &f[1]);
                if (a[1] > x[1]) != (b[1] > x[1]) {
                    let t = (x[1] - a[1]) / (b[1] - a[1]);
                    if x[0] < a[0] + t * (b[0] - a[0]) {
                        inside = !inside;
                    }
                }
            } else if ray_hits_triangle(x, &f[0], &f[1], &f[2]) {
                inside = !inside;
            }
        }
        inside
    }

    /// min(distance from `x` to the nearest facet, `cap`).
    pub fn distance_capped(&self, x: &[f64; D], cap: f64) -> f64 {
        if self.facets.is_empty() {
            return cap;
        }
        let radius = cap + self.reach;
        let mut leaves = Vec::new();
        self.tree
            .leaves_near(&Bounds { lo: *x, hi: *x }, radius * radius, &mut leaves);
        let mut best_sq = cap * cap;
        for leaf in leaves {
            let (s, e) = self.tree.ranges[leaf];
            for f in &self.facets[s..e] {
                best_sq = best_sq.min(facet_dist_sq(x, f));
            }
        }
        best_sq.sqrt()
    }
}

/// A fixed ray direction with irrational-looking components, so that a ray through an
/// edge or a vertex of a structured surface is not the common case.
const RAY: [f64; 3] = [
    0.577_215_664_901_532_9,
    0.318_309_886_183_791_7,
    0.751_988_869_477_116_3,
];

/// Möller–Trumbore: does the ray x + t·RAY, t > 0, cross the triangle (a, b, c)?
fn ray_hits_triangle<const D: usize>(
    x: &[f64; D],
    a: &[f64; D],
    b: &[f64; D],
    c: &[f64; D],
) -> bool {
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let cross = |u: &[f64; D], v: &[f64; 3]| {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    };
    let p = cross(&e2, &RAY);
    let p = [-p[0], -p[1], -p[2]]; // RAY × e2
    let det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
    if det.abs() < 1e-300 {
        return false;
    }
    let s = sub(x, a);
    let u = (s[0] * p[0] + s[1] * p[1] + s[2] * p[2]) / det;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = [
        s[1] * e1[2] - s[2] * e1[1],
        s[2] * e1[0] - s[0] * e1[2],
        s[0] * e1[1] - s[1] * e1[0],
    ];
    let v = (RAY[0] * q[0] + RAY[1] * q[1] + RAY[2] * q[2]) / det;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = (e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]) / det;
    t > 0.0
}

fn centroid<const D: usize>(f: &[[f64; D]; D]) -> [f64; D] {
    let mut c = [0.0; D];
    for v in f {
        for k in 0..D {
            c[k] += v[k] / D as f64;
        }
    }
    c
}

fn sub<const D: usize>(a: &[f64; D], b: &[f64; D]) -> [f64; D] {
    let mut r = [0.0; D];
    for k in 0..D {
        r[k] = a[k] - b[k];
    }
    r
}

fn dot<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    (0..D).map(|k| a[k] * b[k]).sum()
}

/// Squared distance from x to a segment (D = 2) or a triangle (D = 3).
fn facet_dist_sq<const D: usize>(x: &[f64; D], f: &[[f64; D]; D]) -> f64 {
    if D == 2 {
        segment_dist_sq(x, &f[0], &f[1])
    } else {
        triangle_dist_sq(x, &f[0], &f[1], &f[2])
    }
}

fn segment_dist_sq<const D: usize>(x: &[f64; D], a: &[f64; D], b: &[f64; D]) -> f64 {
    let ab = sub(b, a);
    let ax = sub(x, a);
    let len_sq = dot(&ab, &ab);
    let t = if len_sq > 0.0 {
        (dot(&ax, &ab) / len_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut s = 0.0;
    for k in 0..D {
        let d = ax[k] - t * ab[k];
        s += d * d;
    }
    s
}

/// Closest point on a triangle (Ericson, Real-Time Collision Detection, §5.1.5).
fn triangle_dist_sq<const D: usize>(p: &[f64; D], a: &[f64; D], b: &[f64; D], c: &[f64; D]) -> f64 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(&ab, &ap);
    let d2 = dot(&ac, &ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return dot(&ap, &ap);
    }
    let bp = sub(p, b);
    let d3 = dot(&ab, &bp);
    let d4 = dot(&ac, &bp);
    if d3 >= 0.0 && d4 <= d3 {
        return dot(&bp, &bp);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return segment_dist_sq(p, a, b);
    }
    let cp = sub(p, c);
    let d5 = dot(&ab, &cp);
    let d6 = dot(&ac, &cp);
    if d6 >= 0.0 && d5 <= d6 {
        return dot(&cp, &cp);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return segment_dist_sq(p, a, c);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return segment_dist_sq(p, b, c);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    let mut s = 0.0;
    for k in 0..D {
        let q = a[k] + ab[k] * v + ac[k] * w;
        s += (p[k] - q) * (p[k] - q);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    #[test]
    fn square_walls_give_the_distance_to_the_sides() {
        let corners = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let mut facets = Vec::new();
        for k in 0..4 {
            // split every side in 10 segments
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            for s in 0..10 {
                let t0 = s as f64 / 10.0;
                let t1 = (s + 1) as f64 / 10.0;
                facets.push([
                    [a[0] + t0 * (b[0] - a[0]), a[1] + t0 * (b[1] - a[1])],
                    [a[0] + t1 * (b[0] - a[0]), a[1] + t1 * (b[1] - a[1])],
                ]);
            }
        }
        let walls = Walls::new(facets);
        let mut rng = Lcg::new(5);
        for _ in 0..500 {
            let x = [rng.uniform(), rng.uniform()];
            let exact = x[0].min(x[1]).min(1.0 - x[0]).min(1.0 - x[1]);
            assert!((walls.distance_capped(&x, 10.0) - exact).abs() < 1e-14);
            assert!((walls.distance_capped(&x, 0.05) - exact.min(0.05)).abs() < 1e-14);
        }
    }

    #[test]
    fn containment_by_parity_in_a_square_and_a_cube() {
        let c = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let square = Walls::new((0..4).map(|k| [c[k], c[(k + 1) % 4]]).collect());
        assert!(square.contains(&[0.5, 0.5]) && square.contains(&[1e-9, 0.3]));
        assert!(!square.contains(&[-1e-9, 0.3]) && !square.contains(&[0.5, 1.5]));
        // the unit cube as 12 triangles
        let v = |i: usize| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64];
        let quads = [
            [0, 1, 3, 2],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 3, 7, 5],
        ];
        let mut tris = Vec::new();
        for q in quads {
            tris.push([v(q[0]), v(q[1]), v(q[2])]);
            tris.push([v(q[0]), v(q[2]), v(q[3])]);
        }
        let cube = Walls::new(tris);
        let mut rng = Lcg::new(2);
        for _ in 0..2000 {
            let p = [
                1.4 * rng.uniform() - 0.2,
                1.4 * rng.uniform() - 0.2,
                1.4 * rng.uniform() - 0.2,
            ];
            let inside = p.iter().all(|&x| x > 0.0 && x < 1.0);
            assert_eq!(cube.contains(&p), inside, "{p:?}");
        }
    }

    #[test]
    fn triangle_distance_matches_sampling() {
        let mut rng = Lcg::new(9);
        for _ in 0..200 {
            let t: [[f64; 3]; 3] = [
                [rng.uniform(), rng.uniform(), rng.uniform()],
                [rng.uniform(), rng.uniform(), rng.uniform()],
                [rng.uniform(), rng.uniform(), rng.uniform()],
            ];
            let p = [
                2.0 * rng.uniform() - 0.5,
                2.0 * rng.uniform() - 0.5,
                2.0 * rng.uniform() - 0.5,
            ];
            let exact = triangle_dist_sq(&p, &t[0], &t[1], &t[2]).sqrt();
            // brute force over barycentric samples: never below the exact distance, and close
            let mut best = f64::INFINITY;
            let m = 120;
            for i in 0..=m {
                for j in 0..=(m - i) {
                    let (u, v) = (i as f64 / m as f64, j as f64 / m as f64);
                    let q: Vec<f64> = (0..3)
                        .map(|k| t[0][k] + u * (t[1][k] - t[0][k]) + v * (t[2][k] - t[0][k]))
                        .collect();
                    best = best.min(
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                            .sqrt(),
                    );
                }
            }
            assert!(best >= exact - 1e-12, "sampled {best} below exact {exact}");
            assert!(
                best - exact < 0.02,
                "sampled {best} far above exact {exact}"
            );
        }
    }
}
