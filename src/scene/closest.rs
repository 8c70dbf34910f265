//! Closest point on a triangle (Ericson's Voronoi-region method), its feature, and the
//! angle-weighted pseudo-normal sign (Baerentzen & Aanaes 2005).
//!
//! This file is the reference the WGSL kernels port line by line: [`closest_point_on_triangle`]
//! uses only dot products, compares and two divisions, with early returns per region, and
//! [`signed_distance_to_record`] picks `record.n[feature]`.
//!
//! # Sign method
//! For a point p whose closest surface point is q on feature F (face interior, edge or vertex),
//! the sign is `sign(dot(p - q, N_F))` with N_F the angle-weighted pseudo-normal of F:
//! - face: its unit normal `normalize(cross(b - a, c - a))` (counter-clockwise = front = outside);
//! - edge: the normalized sum of the unit normals of the faces sharing that edge;
//! - vertex: the normalized sum over incident faces of (angle at the vertex) x (unit normal).
//!
//! For a closed, consistently oriented, manifold mesh this gives the exact inside/outside sign.
//! For open scans (holes, block borders): a boundary edge has only one face, so its
//! pseudo-normal is that face's normal; a boundary vertex sums only the faces present. Points
//! whose closest feature is a boundary edge or vertex are classified by the half-space of the
//! faces that exist, i.e. the surface is treated as if it continued its local tangent plane
//! across the hole. Far from holes this is the correct sign; near a hole, points "behind" the
//! open rim may flip sign, and the flip region is confined to where the rim is the closest
//! feature. Adjacency is computed per mesh block, welding vertices with bit-identical positions,
//! so every block's records depend on that block alone (incremental bakes stay exact).
//! Where neighbouring faces have opposite orientation and their normals cancel (sum shorter
//! than 1e-6), the feature falls back to the face normal of the triangle itself.

use std::collections::HashMap;

use glam::Vec3;

use super::gpu_layout::TriangleRecord;

/// Feature code of the face interior.
pub const FEATURE_FACE: u32 = 0;
/// Feature code of edge 0 (vertex 0 to 1); edge k is `FEATURE_EDGE0 + k`.
pub const FEATURE_EDGE0: u32 = 1;
/// Feature code of vertex 0; vertex k is `FEATURE_VERTEX0 + k`.
pub const FEATURE_VERTEX0: u32 = 4;

/// The part of a triangle a closest point lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Feature {
    /// The open interior of the face.
    Face,
    /// Edge k, from vertex k to vertex (k+1) mod 3, endpoints excluded.
    Edge(u8),
    /// Vertex k.
    Vertex(u8),
}

impl Feature {
    /// The feature for a code 0..7 (see the module constants); `None` for other codes.
    pub fn from_code(code: u32) -> Option<Feature> {
        match code {
            0 => Some(Feature::Face),
            1..=3 => Some(Feature::Edge((code - 1) as u8)),
            4..=6 => Some(Feature::Vertex((code - 4) as u8)),
            _ => None,
        }
    }

    /// The code 0..7 of this feature, an index into `TriangleRecord::n`.
    pub fn code(self) -> u32 {
        match self {
            Feature::Face => FEATURE_FACE,
            Feature::Edge(k) => FEATURE_EDGE0 + k as u32,
            Feature::Vertex(k) => FEATURE_VERTEX0 + k as u32,
        }
    }
}

/// Closest point to `p` on triangle (a, b, c) and the code of the feature it lies on.
///
/// Ericson, Real-Time Collision Detection, 5.1.5: test the vertex regions, then the edge
/// regions, else project onto the face. Edge k joins vertex k and vertex (k+1) mod 3, so
/// ab = edge 0, bc = edge 1, ca = edge 2. Requires a non-degenerate triangle (all edges of
/// non-zero length); the scene drops degenerate triangles before this is called.
#[inline]
pub fn closest_point_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> (Vec3, u32) {
    let ab = b - a;
    let ac = c - a;
    // Vertex region a.
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, FEATURE_VERTEX0);
    }
    // Vertex region b.
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, FEATURE_VERTEX0 + 1);
    }
    // Edge region ab (edge 0).
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + v * ab, FEATURE_EDGE0);
    }
    // Vertex region c.
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, FEATURE_VERTEX0 + 2);
    }
    // Edge region ca (edge 2).
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + w * ac, FEATURE_EDGE0 + 2);
    }
    // Edge region bc (edge 1).
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + w * (c - b), FEATURE_EDGE0 + 1);
    }
    // Face interior.
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, FEATURE_FACE)
}

/// Signed distance from `p` to a record's triangle: `|p - q|` with the pseudo-normal sign.
///
/// Returns `(signed distance, closest point, feature code)`. A zero dot product counts as
/// positive (outside).
#[inline]
pub fn signed_distance_to_record(p: Vec3, r: &TriangleRecord) -> (f32, Vec3, u32) {
    let (q, f) = closest_point_on_triangle(p, r.vertex(0), r.vertex(1), r.vertex(2));
    let d = p - q;
    let dist = d.length();
    let s = if d.dot(r.normal(f)) < 0.0 { -1.0 } else { 1.0 };
    (s * dist, q, f)
}

/// True when the triangle (a, b, c) has (numerically) zero area and must be dropped.
///
/// The test is `|cross(b - a, c - a)| <= 1e-6 * (longest edge)^2` or any edge of zero
/// length, which also rejects needles whose normal would be meaningless in f32.
pub fn is_degenerate(a: Vec3, b: Vec3, c: Vec3) -> bool {
    let ab = b - a;
    let bc = c - b;
    let ca = a - c;
    let l2 = ab
        .length_squared()
        .max(bc.length_squared())
        .max(ca.length_squared());
    if ab.length_squared() == 0.0 || bc.length_squared() == 0.0 || ca.length_squared() == 0.0 {
        return true;
    }
    let cr = ab.cross(c - a).length();
    !(cr > 1e-6 * l2)
}

fn v4(v: Vec3) -> [f32; 4] {
    [v.x, v.y, v.z, 0.0]
}

fn key(v: Vec3) -> [u32; 3] {
    // +0.0 and -0.0 weld together.
    let f = |x: f32| if x == 0.0 { 0u32 } else { x.to_bits() };
    [f(v.x), f(v.y), f(v.z)]
}

/// Builds the triangle records (vertices + 7 pseudo-normals) of one mesh block.
///
/// `triangles` must be non-degenerate (see [`is_degenerate`]); vertices with bit-identical
/// positions are welded for adjacency. Output order = input triangle order.
pub fn build_records(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Vec<TriangleRecord> {
    // Weld vertices by exact position.
    let mut weld: HashMap<[u32; 3], u32> = HashMap::with_capacity(vertices.len());
    let welded: Vec<u32> = vertices
        .iter()
        .map(|&v| {
            let n = weld.len() as u32;
            *weld.entry(key(v)).or_insert(n)
        })
        .collect();
    let nw = weld.len();
    let mut vsum = vec![Vec3::ZERO; nw];
    let mut esum: HashMap<(u32, u32), Vec3> = HashMap::with_capacity(triangles.len() * 2);
    let mut face_n = Vec::with_capacity(triangles.len());
    for t in triangles {
        let p = [
            vertices[t[0] as usize],
            vertices[t[1] as usize],
            vertices[t[2] as usize],
        ];
        let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
        face_n.push(n);
        for k in 0..3 {
            let w0 = welded[t[k] as usize];
            let w1 = welded[t[(k + 1) % 3] as usize];
            let e = if w0 < w1 { (w0, w1) } else { (w1, w0) };
            *esum.entry(e).or_insert(Vec3::ZERO) += n;
            let u = (p[(k + 1) % 3] - p[k]).normalize_or_zero();
            let v = (p[(k + 2) % 3] - p[k]).normalize_or_zero();
            let angle = u.dot(v).clamp(-1.0, 1.0).acos();
            vsum[w0 as usize] += angle * n;
        }
    }
    let unit_or = |s: Vec3, fallback: Vec3| {
        if s.length() > 1e-6 {
            s.normalize()
        } else {
            fallback
        }
    };
    triangles
        .iter()
        .zip(&face_n)
        .map(|(t, &n)| {
            let mut r = TriangleRecord::default();
            for k in 0..3 {
                r.v[k] = v4(vertices[t[k] as usize]);
            }
            r.n[0] = v4(n);
            for k in 0..3 {
                let w0 = welded[t[k] as usize];
                let w1 = welded[t[(k + 1) % 3] as usize];
                let e = if w0 < w1 { (w0, w1) } else { (w1, w0) };
                let en = esum.get(&e).copied().unwrap_or(n);
                r.n[1 + k] = v4(unit_or(en, n));
                r.n[4 + k] = v4(unit_or(vsum[w0 as usize], n));
            }
            r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force closest point by dense barycentric sampling plus exact edge projections.
    fn reference_closest(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> f32 {
        let seg = |p: Vec3, x: Vec3, y: Vec3| {
            let d = y - x;
            let t = ((p - x).dot(d) / d.length_squared()).clamp(0.0, 1.0);
            (p - (x + t * d)).length()
        };
        let mut best = seg(p, a, b).min(seg(p, b, c)).min(seg(p, c, a));
        // Interior: project on the plane and check barycentric coordinates.
        let n = (b - a).cross(c - a).normalize();
        let q = p - n * (p - a).dot(n);
        let area = |x: Vec3, y: Vec3, z: Vec3| (y - x).cross(z - x).dot(n);
        let tot = area(a, b, c);
        let (u, v, w) = (
            area(q, b, c) / tot,
            area(a, q, c) / tot,
            area(a, b, q) / tot,
        );
        if u >= 0.0 && v >= 0.0 && w >= 0.0 {
            best = best.min((p - q).length());
        }
        best
    }

    fn lcg(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 40) as f32) / ((1u64 << 24) as f32)
    }

    #[test]
    fn closest_point_matches_reference_on_random_triangles() {
        let mut s = 7u64;
        let r = |s: &mut u64| Vec3::new(lcg(s), lcg(s), lcg(s)) * 2.0 - 1.0;
        for _ in 0..5000 {
            let (a, b, c, p) = (r(&mut s), r(&mut s), r(&mut s), r(&mut s) * 2.0);
            if is_degenerate(a, b, c) {
                continue;
            }
            let (q, f) = closest_point_on_triangle(p, a, b, c);
            let d = (p - q).length();
            let dref = reference_closest(p, a, b, c);
            assert!((d - dref).abs() < 1e-5, "d {d} ref {dref} feature {f}");
            assert!(f < 7);
        }
    }

    #[test]
    fn features_are_reported_for_each_voronoi_region() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        let cases = [
            (Vec3::new(0.2, 0.2, 1.0), Feature::Face),
            (Vec3::new(0.5, -1.0, 0.3), Feature::Edge(0)),
            (Vec3::new(1.0, 1.0, 0.0), Feature::Edge(1)),
            (Vec3::new(-1.0, 0.5, 0.0), Feature::Edge(2)),
            (Vec3::new(-1.0, -1.0, 0.0), Feature::Vertex(0)),
            (Vec3::new(2.0, -0.5, 0.0), Feature::Vertex(1)),
            (Vec3::new(-0.5, 2.0, 0.0), Feature::Vertex(2)),
        ];
        for (p, want) in cases {
            let (_, f) = closest_point_on_triangle(p, a, b, c);
            assert_eq!(Feature::from_code(f), Some(want), "point {p}");
            assert_eq!(want.code(), f);
        }
    }

    #[test]
    fn degenerate_triangles_are_detected() {
        assert!(is_degenerate(Vec3::ZERO, Vec3::ZERO, Vec3::X));
        assert!(is_degenerate(Vec3::ZERO, Vec3::X, Vec3::X * 2.0));
        assert!(!is_degenerate(Vec3::ZERO, Vec3::X, Vec3::Y));
    }

    /// A closed unit cube, outward counter-clockwise faces.
    pub(crate) fn cube() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let v: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32))
            .collect();
        let quads = [
            [0, 2, 3, 1], // z = 0, normal -z
            [4, 5, 7, 6], // z = 1, +z
            [0, 1, 5, 4], // y = 0, -y
            [2, 6, 7, 3], // y = 1, +y
            [0, 4, 6, 2], // x = 0, -x
            [1, 3, 7, 5], // x = 1, +x
        ];
        let mut t = Vec::new();
        for q in quads {
            t.push([q[0], q[1], q[2]]);
            t.push([q[0], q[2], q[3]]);
        }
        (v, t)
    }

    #[test]
    fn pseudo_normal_sign_is_exact_on_a_closed_cube() {
        let (v, t) = cube();
        let recs = build_records(&v, &t);
        let mut s = 11u64;
        for _ in 0..3000 {
            let p = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 2.0 - 0.5;
            let mut best = (f32::INFINITY, 0.0f32);
            for r in &recs {
                let (sd, _, _) = signed_distance_to_record(p, r);
                if sd.abs() < best.0 {
                    best = (sd.abs(), sd);
                }
            }
            let inside = p.cmpgt(Vec3::ZERO).all() && p.cmplt(Vec3::ONE).all();
            if best.0 > 1e-4 {
                assert_eq!(best.1 < 0.0, inside, "point {p} sd {}", best.1);
            }
        }
    }

    #[test]
    fn boundary_edge_pseudo_normal_is_the_face_normal() {
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let r = build_records(&v, &[[0, 1, 2]]);
        for k in 0..7 {
            assert!((r[0].normal(k) - Vec3::Z).length() < 1e-6);
        }
    }
}
