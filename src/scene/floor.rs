//! Floor height (the main horizontal support) and a walkable-area estimate.
//!
//! # Floor height
//! Upward-facing triangles (unit normal z >= [`FloorParams::min_up`]) vote their area into a
//! histogram of centroid z with bins of [`FloorParams::bin`]. The floor is the LOWEST peak
//! whose 3-bin window holds at least [`FloorParams::peak_fraction`] of the largest window
//! (so a large table top does not win over the floor, and a few noisy triangles under the
//! floor do not either); the height is the area-weighted mean centroid z of the triangles in
//! that window.
//!
//! # Walkable area
//! A 2D grid over the scene box (cells of [`FloorParams::cell`]). A cell is supported when a
//! floor triangle (upward facing, centroid within `bin` of the floor height) covers it, and
//! blocked when any triangle has surface between `floor + clearance_lo` and
//! `floor + clearance_hi` above it. Coverage is tested by sampling each triangle on a
//! barycentric lattice with spacing <= cell / 2, so it is an estimate: thin gaps under one
//! cell may be missed, and cells only partly covered count fully.

use glam::{UVec2, Vec2, Vec3};

use super::mesh::Scene;

/// Parameters of the floor and walkable-area estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorParams {
    /// Minimum normal z for an upward-facing triangle (cos of the max tilt; 0.95 = 18 deg).
    pub min_up: f32,
    /// Histogram bin (m).
    pub bin: f32,
    /// Fraction of the largest peak a lower peak needs to be the floor.
    pub peak_fraction: f32,
    /// Occupancy cell size (m).
    pub cell: f32,
    /// Lower end of the body clearance band above the floor (m).
    pub clearance_lo: f32,
    /// Upper end of the body clearance band above the floor (m).
    pub clearance_hi: f32,
}

impl Default for FloorParams {
    fn default() -> Self {
        FloorParams {
            min_up: 0.95,
            bin: 0.02,
            peak_fraction: 0.3,
            cell: 0.1,
            clearance_lo: 0.1,
            clearance_hi: 1.8,
        }
    }
}

/// Cell states of the walkable grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Cell {
    /// No floor under it.
    Unsupported = 0,
    /// Floor, nothing in the clearance band: walkable.
    Walkable = 1,
    /// Something in the clearance band.
    Blocked = 2,
}

/// The floor and walkable-area estimate of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorEstimate {
    /// Floor height (z, metres).
    pub height: f32,
    /// Upward-facing area in the floor peak (m^2).
    pub floor_area: f32,
    /// Grid origin (xy of cell (0, 0)'s min corner).
    pub origin: Vec2,
    /// Cell size (m).
    pub cell: f32,
    /// Cell counts.
    pub dims: UVec2,
    /// Cell states, x fastest.
    pub cells: Vec<Cell>,
}

impl FloorEstimate {
    /// Walkable area in m^2.
    pub fn walkable_area(&self) -> f32 {
        self.cells.iter().filter(|&&c| c == Cell::Walkable).count() as f32 * self.cell * self.cell
    }

    /// The cell state under `xy` (Unsupported outside the grid).
    pub fn cell_at(&self, xy: Vec2) -> Cell {
        let u = ((xy - self.origin) / self.cell).floor();
        if u.x < 0.0 || u.y < 0.0 || u.x >= self.dims.x as f32 || u.y >= self.dims.y as f32 {
            return Cell::Unsupported;
        }
        self.cells[u.x as usize + self.dims.x as usize * u.y as usize]
    }
}

/// Calls `f` with points covering the triangle at spacing <= `step`.
fn sample_triangle(a: Vec3, b: Vec3, c: Vec3, step: f32, mut f: impl FnMut(Vec3)) {
    let l = (b - a).length().max((c - b).length()).max((a - c).length());
    let n = ((l / step).ceil() as usize).clamp(1, 512);
    for i in 0..=n {
        for j in 0..=(n - i) {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            f(a + u * (b - a) + v * (c - a));
        }
    }
}

/// Estimates the floor height and walkable grid; None for an empty scene or one without
/// upward-facing surfaces.
pub fn estimate_floor(scene: &Scene, params: &FloorParams) -> Option<FloorEstimate> {
    let bx = scene.aabb()?;
    let nb = ((bx.size().z / params.bin).ceil() as usize + 1).max(1);
    let mut hist = vec![0.0f64; nb];
    let tris = || {
        scene.blocks().flat_map(|b| {
            b.records
                .iter()
                .map(|r| (r.vertex(0), r.vertex(1), r.vertex(2), r.normal(0)))
        })
    };
    let bin_of = |z: f32| (((z - bx.min.z) / params.bin) as usize).min(nb - 1);
    for (a, b, c, n) in tris() {
        if n.z >= params.min_up {
            let area = 0.5 * (b - a).cross(c - a).length();
            hist[bin_of((a.z + b.z + c.z) / 3.0)] += area as f64;
        }
    }
    let window = |i: usize| {
        hist[i.saturating_sub(1)..(i + 2).min(nb)]
            .iter()
            .sum::<f64>()
    };
    let best = (0..nb).map(window).fold(0.0, f64::max);
    if best <= 0.0 {
        return None;
    }
    // Lowest local maximum (of the window sums) that is large enough.
    let peak = (0..nb).find(|&i| {
        let w = window(i);
        w >= params.peak_fraction as f64 * best
            && (i == 0 || w >= window(i - 1))
            && (i + 1 >= nb || w >= window(i + 1))
    })?;
    let (lo, hi) = (
        bx.min.z + peak.saturating_sub(1) as f32 * params.bin,
        bx.min.z + (peak + 2) as f32 * params.bin,
    );
    let (mut sz, mut sa) = (0.0f64, 0.0f64);
    for (a, b, c, n) in tris() {
        let z = (a.z + b.z + c.z) / 3.0;
        if n.z >= params.min_up && z >= lo && z < hi {
            let area = 0.5 * (b - a).cross(c - a).length() as f64;
            sz += area * z as f64;
            sa += area;
        }
    }
    let height = (sz / sa) as f32;
    // Walkable grid.
    let origin = bx.min.truncate();
    let dims = ((bx.size().truncate() / params.cell).ceil().as_uvec2()).max(UVec2::ONE);
    let mut support = vec![false; (dims.x * dims.y) as usize];
    let mut blocked = vec![false; (dims.x * dims.y) as usize];
    let cell_index = |p: Vec3| -> Option<usize> {
        let u = ((p.truncate() - origin) / params.cell).floor();
        (u.x >= 0.0 && u.y >= 0.0 && u.x < dims.x as f32 && u.y < dims.y as f32)
            .then(|| u.x as usize + dims.x as usize * u.y as usize)
    };
    let (zlo, zhi) = (height + params.clearance_lo, height + params.clearance_hi);
    for (a, b, c, n) in tris() {
        let zc = (a.z + b.z + c.z) / 3.0;
        let is_floor = n.z >= params.min_up && (zc - height).abs() <= params.bin;
        let zmin = a.z.min(b.z).min(c.z);
        let zmax = a.z.max(b.z).max(c.z);
        let may_block = zmax >= zlo && zmin <= zhi;
        if !is_floor && !may_block {
            continue;
        }
        sample_triangle(a, b, c, params.cell * 0.5, |p| {
            if let Some(i) = cell_index(p) {
                if is_floor {
                    support[i] = true;
                }
                if may_block && p.z >= zlo && p.z <= zhi {
                    blocked[i] = true;
                }
            }
        });
    }
    let cells = support
        .iter()
        .zip(&blocked)
        .map(|(&s, &b)| match (s, b) {
            (_, true) => Cell::Blocked,
            (true, false) => Cell::Walkable,
            (false, false) => Cell::Unsupported,
        })
        .collect();
    Some(FloorEstimate {
        height,
        floor_area: sa as f32,
        origin,
        cell: params.cell,
        dims,
        cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::RawBlock;

    fn quad(id: u64, lo: Vec2, hi: Vec2, z: f32, up: bool) -> RawBlock {
        let v = vec![
            Vec3::new(lo.x, lo.y, z),
            Vec3::new(hi.x, lo.y, z),
            Vec3::new(hi.x, hi.y, z),
            Vec3::new(lo.x, hi.y, z),
        ];
        let indices = if up {
            vec![0, 1, 2, 0, 2, 3]
        } else {
            vec![0, 2, 1, 0, 3, 2]
        };
        RawBlock {
            id,
            origin: "q".into(),
            vertices: v,
            indices,
        }
    }

    #[test]
    fn floor_is_the_lowest_large_peak_not_the_table_or_noise() {
        let blocks = vec![
            quad(0, Vec2::ZERO, Vec2::new(4.0, 4.0), 0.3, true), // floor 16 m^2
            quad(1, Vec2::new(1.0, 1.0), Vec2::new(3.0, 3.0), 1.05, true), // table 4 m^2 (+ floor under it)
            quad(2, Vec2::new(0.0, 0.0), Vec2::new(0.2, 0.2), -0.2, true), // noise 0.04 m^2
            quad(3, Vec2::new(0.0, 0.0), Vec2::new(4.0, 4.0), 2.6, false), // ceiling, faces down
        ];
        let (s, e) = Scene::from_blocks(blocks);
        assert!(e.is_empty());
        let f = estimate_floor(&s, &FloorParams::default()).expect("floor");
        assert!((f.height - 0.3).abs() < 1e-4, "{}", f.height);
        assert!((f.floor_area - 16.0).abs() < 1e-3);
        // Walkable = floor minus the table's 2 x 2 m (blocked: it is at 0.75 m above floor).
        let w = f.walkable_area();
        assert!((w - 12.0).abs() < 0.5, "walkable {w}");
        assert_eq!(f.cell_at(Vec2::new(2.0, 2.0)), Cell::Blocked);
        assert_eq!(f.cell_at(Vec2::new(0.5, 3.5)), Cell::Walkable);
    }

    #[test]
    fn scene_without_upward_faces_has_no_floor() {
        let (s, _) = Scene::from_blocks(vec![quad(0, Vec2::ZERO, Vec2::ONE, 2.0, false)]);
        assert!(estimate_floor(&s, &FloorParams::default()).is_none());
        assert!(estimate_floor(&Scene::new(), &FloorParams::default()).is_none());
    }
}
