//! Paths on the walkable floor: an occupancy grid, 8-connected A*, line-of-sight waypoints.
//!
//! The grid comes from the floor estimate ([`crate::scene::floor`]) with the body's clearance
//! band: a cell is an obstacle ([`Cell::Blocked`]) when scene geometry lies between
//! [`PathParams::clearance_lo`] and [`PathParams::clearance_hi`] above the floor over it.
//! Obstacles are inflated by the body radius: a cell is free when it is walkable
//! ([`Cell::Walkable`]: scanned floor, nothing in the band) and its centre is at least
//! [`PathParams::body_radius`] from every blocked cell's square. Cells without scanned floor
//! ([`Cell::Unsupported`]: holes in a scan, the outside) are not free but are not inflated
//! (a hole in a scan is not an obstacle the body would touch).
//!
//! [`OccupancyGrid::find_path`] runs A* over free cells (8-connected, no corner cutting:
//! a diagonal step needs both side cells free; octile heuristic, step costs 1 and sqrt 2
//! cells), then simplifies the cell path to waypoints by line of sight (greedy: from each
//! waypoint, the farthest later path cell whose straight segment stays on free cells).
//! A start inside the inflated zone (the body standing up next to furniture) is snapped to
//! the nearest free cell within [`PathParams::snap_radius`]; a goal that is not free, or one
//! that cannot be reached, is an error that offers the nearest free / reachable point.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::{UVec2, Vec2};
use thiserror::Error;

use crate::scene::floor::{Cell, FloorEstimate, FloorParams, estimate_floor};
use crate::scene::mesh::Scene;

/// Parameters of the occupancy grid and the search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathParams {
    /// Grid cell size (m).
    pub cell: f32,
    /// Geometry above the floor from this height blocks a cell (m).
    pub clearance_lo: f32,
    /// Geometry above the floor up to this height blocks a cell (m; about head height).
    pub clearance_hi: f32,
    /// Body radius the obstacles are inflated by (m).
    pub body_radius: f32,
    /// A start that is not free snaps to the nearest free cell within this distance (m).
    pub snap_radius: f32,
}

impl Default for PathParams {
    fn default() -> Self {
        PathParams {
            cell: 0.1,
            clearance_lo: 0.1,
            clearance_hi: 1.7,
            body_radius: 0.25,
            snap_radius: 0.6,
        }
    }
}

impl PathParams {
    /// The floor-estimate parameters this grid needs (default floor detection, this cell and
    /// clearance band).
    pub fn floor_params(&self) -> FloorParams {
        FloorParams {
            cell: self.cell,
            clearance_lo: self.clearance_lo,
            clearance_hi: self.clearance_hi,
            ..FloorParams::default()
        }
    }
}

/// Why no path was found.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum PathError {
    /// The scene has no floor.
    #[error("the scene has no floor to walk on")]
    NoFloor,
    /// The start is neither free nor within the snap radius of a free cell.
    #[error("start ({:.2}, {:.2}) is not on free floor and no free cell is within {radius} m", .start.x, .start.y)]
    StartBlocked {
        /// The start asked for.
        start: Vec2,
        /// The snap radius used.
        radius: f32,
    },
    /// The goal is not on free floor.
    #[error("goal ({:.2}, {:.2}) is not on free floor{}", .goal.x, .goal.y, nearest_text(.nearest))]
    GoalBlocked {
        /// The goal asked for.
        goal: Vec2,
        /// The nearest free cell centre, if any.
        nearest: Option<Vec2>,
    },
    /// No free route joins start and goal.
    #[error("goal ({:.2}, {:.2}) cannot be reached from ({:.2}, {:.2}); nearest reachable point ({:.2}, {:.2}), {:.2} m from the goal",
        .goal.x, .goal.y, .start.x, .start.y, .nearest.x, .nearest.y, (*.nearest - *.goal).length())]
    Unreachable {
        /// The start.
        start: Vec2,
        /// The goal.
        goal: Vec2,
        /// The reachable cell centre closest to the goal.
        nearest: Vec2,
    },
}

fn nearest_text(n: &Option<Vec2>) -> String {
    match n {
        Some(p) => format!("; nearest free point ({:.2}, {:.2})", p.x, p.y),
        None => String::new(),
    }
}

/// A path: waypoints from start to goal (both included) and its length.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    /// Waypoints, metres in the scene frame; the first is the start, the last the goal.
    pub waypoints: Vec<Vec2>,
    /// Total length of the waypoint polyline (m).
    pub length: f32,
    /// Number of grid cells A* visited (closed), a measure of the work done.
    pub expanded: usize,
}

/// Free / not-free cells of the walkable floor, obstacles inflated by the body radius.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    /// Grid origin (xy of cell (0, 0)'s min corner).
    pub origin: Vec2,
    /// Cell size (m).
    pub cell: f32,
    /// Cell counts.
    pub dims: UVec2,
    /// Floor height (z).
    pub floor_z: f32,
    /// The parameters used.
    pub params: PathParams,
    free: Vec<bool>,
}

const NEIGHBOURS: [(i32, i32); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

impl OccupancyGrid {
    /// Builds the grid of a scene (floor estimate with the path's clearance band).
    ///
    /// # Errors
    /// [`PathError::NoFloor`] for a scene without a floor.
    pub fn build(scene: &Scene, params: PathParams) -> Result<OccupancyGrid, PathError> {
        let floor = estimate_floor(scene, &params.floor_params()).ok_or(PathError::NoFloor)?;
        Ok(Self::from_floor(&floor, params))
    }

    /// Builds the grid from a floor estimate (its cells and clearance band are used as they
    /// are; `params.cell` and the band should match the estimate's, see
    /// [`PathParams::floor_params`]).
    pub fn from_floor(floor: &FloorEstimate, params: PathParams) -> OccupancyGrid {
        let (nx, ny) = (floor.dims.x as i32, floor.dims.y as i32);
        let c = floor.cell;
        let mut free: Vec<bool> = floor.cells.iter().map(|&s| s == Cell::Walkable).collect();
        // Inflate: a cell is not free when its centre is within body_radius of a blocked
        // cell's square. Offsets (di, dj) between centres: the distance to the square is
        // max(|d| c - c/2, 0) per axis.
        let r = params.body_radius.max(0.0);
        let reach = ((r / c) + 0.5).ceil() as i32;
        let mut offsets = Vec::new();
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let dx = ((di.abs() as f32) * c - 0.5 * c).max(0.0);
                let dy = ((dj.abs() as f32) * c - 0.5 * c).max(0.0);
                if dx * dx + dy * dy < r * r {
                    offsets.push((di, dj));
                }
            }
        }
        for j in 0..ny {
            for i in 0..nx {
                if floor.cells[(i + nx * j) as usize] != Cell::Blocked {
                    continue;
                }
                for &(di, dj) in &offsets {
                    let (a, b) = (i + di, j + dj);
                    if a >= 0 && b >= 0 && a < nx && b < ny {
                        free[(a + nx * b) as usize] = false;
                    }
                }
            }
        }
        OccupancyGrid {
            origin: floor.origin,
            cell: c,
            dims: floor.dims,
            floor_z: floor.height,
            params,
            free,
        }
    }

    /// Number of free cells.
    pub fn free_count(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }

    /// The cell holding `xy`, if inside the grid.
    pub fn cell_of(&self, xy: Vec2) -> Option<UVec2> {
        let u = ((xy - self.origin) / self.cell).floor();
        (u.x >= 0.0 && u.y >= 0.0 && u.x < self.dims.x as f32 && u.y < self.dims.y as f32)
            .then(|| u.as_uvec2())
    }

    /// The centre of a cell.
    pub fn centre(&self, c: UVec2) -> Vec2 {
        self.origin + (c.as_vec2() + 0.5) * self.cell
    }

    fn idx(&self, c: UVec2) -> usize {
        (c.x + self.dims.x * c.y) as usize
    }

    fn free_ij(&self, i: i32, j: i32) -> bool {
        i >= 0
            && j >= 0
            && i < self.dims.x as i32
            && j < self.dims.y as i32
            && self.free[(i + self.dims.x as i32 * j) as usize]
    }

    /// True when `xy` lies in a free cell.
    pub fn is_free(&self, xy: Vec2) -> bool {
        self.cell_of(xy).is_some_and(|c| self.free[self.idx(c)])
    }

    /// The free cell centre nearest to `xy` within `max_dist` (m), if any.
    pub fn nearest_free(&self, xy: Vec2, max_dist: f32) -> Option<Vec2> {
        let u = ((xy - self.origin) / self.cell).floor();
        let r = (max_dist / self.cell).ceil() as i32 + 1;
        let mut best: Option<(f32, Vec2)> = None;
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (u.x as i32 + di, u.y as i32 + dj);
                if !self.free_ij(i, j) {
                    continue;
                }
                let p = self.centre(UVec2::new(i as u32, j as u32));
                let d = (p - xy).length();
                if d <= max_dist && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, p));
                }
            }
        }
        best.map(|(_, p)| p)
    }

    /// True when every point of the segment `a`-`b` lies in a free cell (sampled at a
    /// quarter cell).
    pub fn segment_free(&self, a: Vec2, b: Vec2) -> bool {
        let n = (((b - a).length() / (0.25 * self.cell)).ceil() as usize).max(1);
        (0..=n).all(|k| self.is_free(a.lerp(b, k as f32 / n as f32)))
    }

    /// Free regions: a region id per cell (`u32::MAX` for cells that are not free), with the
    /// connectivity of [`Self::find_path`] (8-connected, no corner cutting), and the cell
    /// count of each region. Ids follow the lowest cell index of each region.
    pub fn regions(&self) -> (Vec<u32>, Vec<usize>) {
        let n = self.free.len();
        let nx = self.dims.x as i32;
        let mut id = vec![u32::MAX; n];
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for s in 0..n {
            if !self.free[s] || id[s] != u32::MAX {
                continue;
            }
            let r = sizes.len() as u32;
            id[s] = r;
            stack.push(s);
            let mut count = 0usize;
            while let Some(c) = stack.pop() {
                count += 1;
                let (i, j) = ((c as i32) % nx, (c as i32) / nx);
                for &(di, dj) in &NEIGHBOURS {
                    let (a, b) = (i + di, j + dj);
                    if !self.free_ij(a, b)
                        || (di != 0
                            && dj != 0
                            && !(self.free_ij(i + di, j) && self.free_ij(i, j + dj)))
                    {
                        continue;
                    }
                    let k = (a + nx * b) as usize;
                    if id[k] == u32::MAX {
                        id[k] = r;
                        stack.push(k);
                    }
                }
            }
            sizes.push(count);
        }
        (id, sizes)
    }

    /// A deterministic place to start a body on: in the free region ([`Self::regions`]) of the
    /// free cell nearest to `near` (within 1.5 m; the region a walk to `near` can use), else
    /// in the largest free region (ties: the lowest id), the centre of the cell farthest from
    /// every cell that is not free (the most open spot; chamfer distance with steps 1 and
    /// sqrt 2 cells, cells outside the grid count as not free); ties go to the lowest cell
    /// index. Returns the point and its clearance (m), or `None` without free cells.
    pub fn open_start(&self, near: Option<Vec2>) -> Option<(Vec2, f32)> {
        let (id, sizes) = self.regions();
        let largest =
            (0..sizes.len()).max_by(|&a, &b| sizes[a].cmp(&sizes[b]).then(b.cmp(&a)))? as u32;
        let big = near
            .and_then(|p| self.nearest_free(p, 1.5))
            .and_then(|p| self.cell_of(p))
            .map_or(largest, |c| id[self.idx(c)]);
        let (nx, ny) = (self.dims.x as i32, self.dims.y as i32);
        // Two-pass chamfer distance (in cells) to the nearest cell that is not free.
        let inf = f32::INFINITY;
        let mut d: Vec<f32> = self
            .free
            .iter()
            .map(|&f| if f { inf } else { 0.0 })
            .collect();
        let at = |d: &Vec<f32>, i: i32, j: i32| {
            if i < 0 || j < 0 || i >= nx || j >= ny {
                0.0
            } else {
                d[(i + nx * j) as usize]
            }
        };
        let r2 = std::f32::consts::SQRT_2;
        for j in 0..ny {
            for i in 0..nx {
                let k = (i + nx * j) as usize;
                if d[k] == 0.0 {
                    continue;
                }
                let v = (at(&d, i - 1, j) + 1.0)
                    .min(at(&d, i, j - 1) + 1.0)
                    .min(at(&d, i - 1, j - 1) + r2)
                    .min(at(&d, i + 1, j - 1) + r2);
                d[k] = d[k].min(v);
            }
        }
        for j in (0..ny).rev() {
            for i in (0..nx).rev() {
                let k = (i + nx * j) as usize;
                if d[k] == 0.0 {
                    continue;
                }
                let v = (at(&d, i + 1, j) + 1.0)
                    .min(at(&d, i, j + 1) + 1.0)
                    .min(at(&d, i + 1, j + 1) + r2)
                    .min(at(&d, i - 1, j + 1) + r2);
                d[k] = d[k].min(v);
            }
        }
        let mut best: Option<(usize, f32)> = None;
        for (k, &r) in id.iter().enumerate() {
            if r == big && best.is_none_or(|(_, b)| d[k] > b) {
                best = Some((k, d[k]));
            }
        }
        best.map(|(k, c)| {
            let cell = UVec2::new(k as u32 % self.dims.x, k as u32 / self.dims.x);
            (self.centre(cell), c * self.cell)
        })
    }

    /// An 8-connected A* path from `start` to `goal`, simplified to line-of-sight waypoints.
    ///
    /// # Errors
    /// [`PathError::StartBlocked`], [`PathError::GoalBlocked`] (with the nearest free point)
    /// or [`PathError::Unreachable`] (with the nearest reachable point).
    pub fn find_path(&self, start: Vec2, goal: Vec2) -> Result<Path, PathError> {
        let s_xy = if self.is_free(start) {
            start
        } else {
            self.nearest_free(start, self.params.snap_radius)
                .ok_or(PathError::StartBlocked {
                    start,
                    radius: self.params.snap_radius,
                })?
        };
        if !self.is_free(goal) {
            return Err(PathError::GoalBlocked {
                goal,
                nearest: self.nearest_free(goal, 2.0),
            });
        }
        let (Some(sc), Some(gc)) = (self.cell_of(s_xy), self.cell_of(goal)) else {
            return Err(PathError::GoalBlocked {
                goal,
                nearest: None,
            });
        };
        let n = self.free.len();
        let mut g = vec![f32::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut closed = vec![false; n];
        let mut heap = BinaryHeap::new();
        let h = |c: UVec2| {
            let d = (c.as_ivec2() - gc.as_ivec2()).abs();
            let (lo, hi) = (d.x.min(d.y) as f32, d.x.max(d.y) as f32);
            (hi - lo) + lo * std::f32::consts::SQRT_2
        };
        let (si, gi) = (self.idx(sc), self.idx(gc));
        g[si] = 0.0;
        // Non-negative f32 bit patterns order like the numbers.
        heap.push(Reverse((h(sc).to_bits(), si as u32)));
        let mut expanded = 0usize;
        let nx = self.dims.x as i32;
        while let Some(Reverse((_, ci))) = heap.pop() {
            let ci = ci as usize;
            if closed[ci] {
                continue;
            }
            closed[ci] = true;
            expanded += 1;
            if ci == gi {
                break;
            }
            let (i, j) = ((ci as i32) % nx, (ci as i32) / nx);
            for &(di, dj) in &NEIGHBOURS {
                let (a, b) = (i + di, j + dj);
                if !self.free_ij(a, b) {
                    continue;
                }
                if di != 0 && dj != 0 && !(self.free_ij(i + di, j) && self.free_ij(i, j + dj)) {
                    continue;
                }
                let ni = (a + nx * b) as usize;
                if closed[ni] {
                    continue;
                }
                let step = if di != 0 && dj != 0 {
                    std::f32::consts::SQRT_2
                } else {
                    1.0
                };
                let ng = g[ci] + step;
                if ng < g[ni] {
                    g[ni] = ng;
                    parent[ni] = ci as u32;
                    let f = ng + h(UVec2::new(a as u32, b as u32));
                    heap.push(Reverse((f.to_bits(), ni as u32)));
                }
            }
        }
        if !closed[gi] {
            let nearest = (0..n)
                .filter(|&k| closed[k])
                .map(|k| {
                    let c = UVec2::new(k as u32 % self.dims.x, k as u32 / self.dims.x);
                    self.centre(c)
                })
                .min_by(|p, q| (*p - goal).length().total_cmp(&(*q - goal).length()))
                .unwrap_or(s_xy);
            return Err(PathError::Unreachable {
                start,
                goal,
                nearest,
            });
        }
        // Cell path, start to goal, with the exact endpoints.
        let mut cells = vec![gi];
        while *cells.last().unwrap_or(&si) != si {
            let p = parent[*cells.last().unwrap_or(&si)];
            if p == u32::MAX {
                break;
            }
            cells.push(p as usize);
        }
        cells.reverse();
        let mut pts: Vec<Vec2> = cells
            .iter()
            .map(|&k| self.centre(UVec2::new(k as u32 % self.dims.x, k as u32 / self.dims.x)))
            .collect();
        pts[0] = s_xy;
        if let Some(last) = pts.last_mut() {
            *last = goal;
        }
        let mut waypoints = Vec::new();
        if s_xy != start {
            waypoints.push(start);
        }
        waypoints.push(pts[0]);
        let mut k = 0;
        while k + 1 < pts.len() {
            let mut far = k + 1;
            for m in (k + 2..pts.len()).rev() {
                if self.segment_free(pts[k], pts[m]) {
                    far = m;
                    break;
                }
            }
            waypoints.push(pts[far]);
            k = far;
        }
        let length = waypoints.windows(2).map(|w| (w[1] - w[0]).length()).sum();
        Ok(Path {
            waypoints,
            length,
            expanded,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::mesh::RawBlock;
    use glam::Vec3;

    fn floor_quad(id: u64, lo: Vec2, hi: Vec2) -> RawBlock {
        RawBlock {
            id,
            origin: "floor".into(),
            vertices: vec![
                Vec3::new(lo.x, lo.y, 0.0),
                Vec3::new(hi.x, lo.y, 0.0),
                Vec3::new(hi.x, hi.y, 0.0),
                Vec3::new(lo.x, hi.y, 0.0),
            ],
            indices: vec![0, 1, 2, 0, 2, 3],
        }
    }

    /// A closed box obstacle from `lo` to `hi`.
    fn wall(id: u64, lo: Vec3, hi: Vec3) -> RawBlock {
        let mut b = RawBlock::cube(id, Vec3::ZERO, 1.0);
        for v in &mut b.vertices {
            *v = lo + *v * (hi - lo);
        }
        b
    }

    /// A 6 x 4 m room with a wall across x = 3 from y = 0 to y = 3 (a 1 m gap at the top).
    fn walled_room(gap: bool) -> Scene {
        let top = if gap { 3.0 } else { 4.0 };
        let (s, errs) = Scene::from_blocks([
            floor_quad(0, Vec2::ZERO, Vec2::new(6.0, 4.0)),
            wall(1, Vec3::new(2.9, 0.0, 0.0), Vec3::new(3.1, top, 2.0)),
        ]);
        assert!(errs.is_empty(), "{errs:?}");
        s
    }

    #[test]
    fn path_goes_around_the_wall_through_the_gap() {
        let grid = OccupancyGrid::build(&walled_room(true), PathParams::default()).expect("grid");
        let (a, b) = (Vec2::new(1.0, 1.0), Vec2::new(5.0, 1.0));
        let p = grid.find_path(a, b).expect("path");
        assert_eq!(p.waypoints.first(), Some(&a));
        assert_eq!(p.waypoints.last(), Some(&b));
        // Every segment stays on free cells, so at least body_radius from the wall.
        for w in p.waypoints.windows(2) {
            assert!(grid.segment_free(w[0], w[1]), "{:?}", p.waypoints);
        }
        // It has to pass through the 1 m gap above y = 3.
        assert!(p.waypoints.iter().any(|w| w.y > 3.0), "{:?}", p.waypoints);
        // Straight line is 4 m; around the wall end it is at least 2 * hypot(2, 2.25).
        assert!(p.length > 5.9 && p.length < 7.5, "{}", p.length);
        assert!(p.waypoints.len() <= 5, "{:?}", p.waypoints);
        // The straight line is blocked.
        assert!(!grid.segment_free(a, b));
    }

    #[test]
    fn open_floor_path_is_one_straight_segment() {
        let grid = OccupancyGrid::build(&walled_room(true), PathParams::default()).expect("grid");
        let p = grid
            .find_path(Vec2::new(0.6, 0.6), Vec2::new(2.2, 3.4))
            .expect("path");
        assert_eq!(p.waypoints.len(), 2, "{:?}", p.waypoints);
        assert!((p.length - (Vec2::new(1.6, 2.8)).length()).abs() < 1e-5);
    }

    #[test]
    fn goal_behind_a_closed_wall_is_unreachable_with_the_nearest_point() {
        let grid = OccupancyGrid::build(&walled_room(false), PathParams::default()).expect("grid");
        let e = grid
            .find_path(Vec2::new(1.0, 1.0), Vec2::new(5.0, 1.0))
            .expect_err("closed wall");
        let PathError::Unreachable { nearest, .. } = e else {
            panic!("{e:?}");
        };
        // The nearest reachable point is on our side, just off the inflated wall.
        assert!(
            nearest.x <= 2.9 - 0.25 + 1e-4 && nearest.x > 2.3,
            "{nearest}"
        );
        assert!((nearest.y - 1.0).abs() < 0.11, "{nearest}");
        assert!(e.to_string().contains("cannot be reached"), "{e}");
    }

    #[test]
    fn goal_on_an_obstacle_is_an_error_offering_free_floor() {
        let grid = OccupancyGrid::build(&walled_room(true), PathParams::default()).expect("grid");
        let goal = Vec2::new(3.0, 1.0);
        match grid.find_path(Vec2::new(1.0, 1.0), goal) {
            Err(PathError::GoalBlocked {
                nearest: Some(n), ..
            }) => {
                assert!(grid.is_free(n));
                assert!((n - goal).length() < 0.5, "{n}");
            }
            other => panic!("{other:?}"),
        }
        // Outside the room entirely: no floor, an error too.
        assert!(matches!(
            grid.find_path(Vec2::new(1.0, 1.0), Vec2::new(9.0, 9.0)),
            Err(PathError::GoalBlocked { nearest: None, .. })
        ));
    }

    #[test]
    fn start_next_to_an_obstacle_snaps_to_free_floor() {
        let grid = OccupancyGrid::build(&walled_room(true), PathParams::default()).expect("grid");
        // 0.15 m from the wall face: inside the inflated zone.
        let start = Vec2::new(2.75, 1.0);
        assert!(!grid.is_free(start));
        let p = grid.find_path(start, Vec2::new(1.0, 1.0)).expect("path");
        assert_eq!(p.waypoints[0], start);
        assert!(grid.is_free(p.waypoints[1]));
        assert!((p.waypoints[1] - start).length() <= 0.6);
        // Far inside the wall's footprint: too far to snap.
        let far = PathParams {
            snap_radius: 0.05,
            ..PathParams::default()
        };
        let g2 = OccupancyGrid::build(&walled_room(true), far).expect("grid");
        assert!(matches!(
            g2.find_path(Vec2::new(3.0, 1.0), Vec2::new(1.0, 1.0)),
            Err(PathError::StartBlocked { .. })
        ));
    }

    #[test]
    fn inflation_keeps_free_cells_a_body_radius_from_obstacles() {
        let grid = OccupancyGrid::build(&walled_room(true), PathParams::default()).expect("grid");
        // Wall face at x = 2.9: a free cell centre is >= 0.25 m from the blocked cells, which
        // cover the wall's x range (cells 29 and 30, x in [2.9, 3.1)).
        assert!(!grid.is_free(Vec2::new(2.75, 1.0)));
        assert!(grid.is_free(Vec2::new(2.55, 1.0)));
        assert!(grid.is_free(Vec2::new(3.45, 1.0)));
        assert!(!grid.is_free(Vec2::new(3.25, 1.0)));
    }

    #[test]
    fn open_start_is_the_most_open_free_cell_of_the_largest_region() {
        // Closed wall: two regions, x < 2.65 (about 2.4 m wide) and x > 3.35 (about 2.4 m);
        // with the gap they join. Either way the start is free, and on a wall-less strip
        // the most open cell is the middle of the larger side.
        for gap in [true, false] {
            let grid =
                OccupancyGrid::build(&walled_room(gap), PathParams::default()).expect("grid");
            let (p, clear) = grid.open_start(None).expect("a start");
            assert!(grid.is_free(p), "{p}");
            let (id, sizes) = grid.regions();
            assert_eq!(sizes.len(), if gap { 1 } else { 2 }, "{sizes:?}");
            // Largest region, ties to the lowest id (the two sides are equal without the gap).
            let big = (0..sizes.len())
                .max_by(|&a, &b| sizes[a].cmp(&sizes[b]).then(b.cmp(&a)))
                .expect("regions");
            let c = grid.cell_of(p).expect("in grid");
            assert_eq!(id[grid.idx(c)], big as u32);
            // Clearance from the wall's inflated edge or the floor's edge: at least 0.9 m on
            // these 2.4-3 m wide free areas.
            assert!(clear > 0.9, "{clear} at {p}");
            assert!((p.y - 2.0).abs() < 1.0, "{p}");
            // Near a point on the right of the wall: a start on the right side.
            let (q, _) = grid.open_start(Some(Vec2::new(5.0, 1.0))).expect("a start");
            assert!(grid.is_free(q));
            if !gap {
                assert!(q.x > 3.1, "{q}");
            }
        }
    }

    #[test]
    fn empty_scene_has_no_floor() {
        assert_eq!(
            OccupancyGrid::build(&Scene::new(), PathParams::default()),
            Err(PathError::NoFloor)
        );
    }
}
