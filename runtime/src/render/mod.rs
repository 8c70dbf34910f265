//! CPU preview renderer: rasterises meshes, lines and points into PNG images.
//!
//! A small software rasteriser for previews (no GPU): triangles with a z-buffer, flat
//! per-face Lambert + ambient shading from a fixed world light (two-sided, since scans are
//! open and their winding is not consistent), optional back-face culling, thick lines and
//! round points for skeletons, paths and markers, and supersampling for anti-aliasing.
//! Inputs are plain slices (`&[Vec3]` vertices, `&[[u32; 3]]` faces) so any mesh source
//! works. World convention: metres, z up, the body faces +y (see [`Camera`]).
//!
//! ```no_run
//! use dip_runtime::render::{Camera, Canvas, Projection, RenderOptions};
//! use glam::Vec3;
//! let cam = Camera::front(Vec3::new(0.0, 0.0, 0.9), 4.0, Projection::Perspective { fov_y: 0.6 });
//! let mut canvas = Canvas::new(800, 600, cam, RenderOptions::default());
//! let vertices = [Vec3::ZERO, Vec3::X, Vec3::Z];
//! canvas.draw_mesh(&vertices, &[[0, 1, 2]], [200, 120, 90]).expect("indices in range");
//! canvas.finish().save_png("out.png").expect("writable");
//! ```

mod camera;
mod font;
mod image;
mod views;

pub use camera::{Camera, Projection, ViewPoint};
pub use font::{ADVANCE as FONT_ADVANCE, GLYPH_H as FONT_HEIGHT};
pub use image::{Image, grid};
pub use views::{SkeletonRef, front_side_views, skeleton_segments};

use glam::Vec3;

/// Errors from rendering and image input/output.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A file could not be opened, created or written.
    #[error("{path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// PNG encoding failed.
    #[error("{path}: PNG encoding failed: {source}")]
    PngEncode {
        /// File path (or `<memory>`).
        path: String,
        /// Underlying error.
        #[source]
        source: png::EncodingError,
    },
    /// PNG decoding failed (malformed or truncated file).
    #[error("{path}: PNG decoding failed: {source}")]
    PngDecode {
        /// File path.
        path: String,
        /// Underlying error.
        #[source]
        source: png::DecodingError,
    },
    /// A valid PNG in a format this reader does not handle.
    #[error("{path}: unsupported PNG ({what}); only 8-bit RGB/RGBA is read")]
    UnsupportedPng {
        /// File path.
        path: String,
        /// What is unsupported.
        what: String,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: got {got}, expected {expected}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A face or segment refers to a vertex that does not exist.
    #[error("element {element} refers to vertex {index}, but there are only {count} vertices")]
    IndexOutOfRange {
        /// Face or segment number.
        element: usize,
        /// The offending index.
        index: u32,
        /// Number of vertices given.
        count: usize,
    },
}

/// A fixed directional light, shading each face by `ambient + diffuse * |n . direction|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Direction towards the light (world; normalised when used).
    pub direction: Vec3,
    /// Ambient term (0..1).
    pub ambient: f32,
    /// Diffuse term (0..1).
    pub diffuse: f32,
}

impl Default for Light {
    /// Light from above, slightly in front (+y) and to the right (+x) of a body.
    fn default() -> Light {
        Light {
            direction: Vec3::new(0.35, 0.6, 1.0),
            ambient: 0.35,
            diffuse: 0.65,
        }
    }
}

/// Rendering options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Supersampling factor per axis (1 = none, 2 = 4 samples per pixel); clamped to 1..=4.
    pub supersample: u32,
    /// Background colour.
    pub background: [u8; 3],
    /// The light.
    pub light: Light,
    /// Skip triangles facing away from the camera (counter-clockwise seen from the front
    /// is front-facing). Off by default: scans are open and inconsistently wound.
    pub cull_back_faces: bool,
}

impl Default for RenderOptions {
    /// 2x2 supersampling, light grey background, default light, no culling.
    fn default() -> RenderOptions {
        RenderOptions {
            supersample: 2,
            background: [235, 235, 240],
            light: Light::default(),
            cull_back_faces: false,
        }
    }
}

/// How lines and points are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stroke {
    /// Colour.
    pub color: [u8; 3],
    /// Line width or point diameter, in output pixels.
    pub width_px: f32,
    /// Hidden behind nearer surfaces when true; drawn over everything when false (and then
    /// it writes no depth).
    pub depth_test: bool,
}

impl Stroke {
    /// A depth-tested stroke.
    pub fn new(color: [u8; 3], width_px: f32) -> Stroke {
        Stroke {
            color,
            width_px,
            depth_test: true,
        }
    }

    /// The same stroke drawn on top of everything (no depth test).
    pub fn on_top(mut self) -> Stroke {
        self.depth_test = false;
        self
    }
}

/// A mesh to draw: vertices, triangles and one colour.
#[derive(Clone, Copy, Debug)]
pub struct MeshRef<'a> {
    /// Vertex positions (world).
    pub vertices: &'a [Vec3],
    /// Triangles, indices into `vertices`.
    pub faces: &'a [[u32; 3]],
    /// Base colour.
    pub color: [u8; 3],
}

/// Lines and points are pulled this far towards the camera (metres) before the depth test,
/// so that a path drawn on a surface is not hidden by it.
pub const LINE_DEPTH_BIAS: f32 = 0.01;

/// A screen-space vertex: pixel position and depth key (larger is nearer).
#[derive(Clone, Copy, Debug)]
struct ScreenVertex {
    x: f64,
    y: f64,
    key: f32,
}

/// A render target with a z-buffer at the supersampled resolution.
#[derive(Clone, Debug)]
pub struct Canvas {
    w: u32,
    h: u32,
    ss: u32,
    iw: u32,
    ih: u32,
    camera: Camera,
    options: RenderOptions,
    scale: f32,
    color: Vec<[u8; 3]>,
    depth: Vec<f32>,
    view: Vec<ViewPoint>,
}

impl Canvas {
    /// An empty `w x h` canvas (sizes are clamped to at least 1) seen through `camera`.
    pub fn new(w: u32, h: u32, camera: Camera, options: RenderOptions) -> Canvas {
        let (w, h) = (w.max(1), h.max(1));
        let ss = options.supersample.clamp(1, 4);
        let (iw, ih) = (w * ss, h * ss);
        let n = iw as usize * ih as usize;
        Canvas {
            w,
            h,
            ss,
            iw,
            ih,
            camera,
            options,
            scale: camera.scale(ih),
            color: vec![options.background; n],
            depth: vec![f32::NEG_INFINITY; n],
            view: Vec::new(),
        }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Output size `(w, h)` in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.w, self.h)
    }

    /// Draws a triangle mesh in one colour, shaded per face. Triangles with non-finite or
    /// coincident vertices are skipped. Returns the number of triangles rasterised (after
    /// culling and near-plane clipping, before the depth test).
    ///
    /// # Errors
    /// [`RenderError::IndexOutOfRange`] if a face refers to a missing vertex (nothing is drawn).
    pub fn draw_mesh(
        &mut self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        color: [u8; 3],
    ) -> Result<usize, RenderError> {
        self.draw_faces(vertices, faces, |_| color)
    }

    /// Draws a triangle mesh with one colour per face (e.g. to highlight contact or
    /// penetration), shaded as [`Canvas::draw_mesh`].
    ///
    /// # Errors
    /// [`RenderError::LengthMismatch`] unless there is one colour per face,
    /// [`RenderError::IndexOutOfRange`] as for [`Canvas::draw_mesh`]; nothing is drawn then.
    pub fn draw_mesh_face_colors(
        &mut self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        colors: &[[u8; 3]],
    ) -> Result<usize, RenderError> {
        if colors.len() != faces.len() {
            return Err(RenderError::LengthMismatch {
                what: "face colours",
                expected: faces.len(),
                got: colors.len(),
            });
        }
        self.draw_faces(vertices, faces, |i| colors[i])
    }

    fn draw_faces(
        &mut self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        color_of: impl Fn(usize) -> [u8; 3],
    ) -> Result<usize, RenderError> {
        check_indices(faces.iter().map(|f| f.as_slice()), vertices.len())?;
        let mut view = std::mem::take(&mut self.view);
        view.clear();
        view.extend(vertices.iter().map(|&p| self.camera.to_view(p)));
        let light = self.options.light;
        let ldir = light.direction.try_normalize().unwrap_or(Vec3::Z);
        let mut drawn = 0;
        for (fi, f) in faces.iter().enumerate() {
            let (a, b, c) = (
                vertices[f[0] as usize],
                vertices[f[1] as usize],
                vertices[f[2] as usize],
            );
            let n = (b - a).cross(c - a);
            let len = n.length();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            if self.options.cull_back_faces {
                let to_eye = if self.camera.is_perspective() {
                    self.camera.eye - a
                } else {
                    -self.camera.forward
                };
                if n.dot(to_eye) <= 0.0 {
                    continue;
                }
            }
            let shade = (light.ambient + light.diffuse * (n.dot(ldir) / len).abs()).clamp(0.0, 1.0);
            let col = color_of(fi).map(|c| (c as f32 * shade).round() as u8);
            let tri = [
                view[f[0] as usize],
                view[f[1] as usize],
                view[f[2] as usize],
            ];
            drawn += self.clip_and_fill(tri, col, 0.0, true);
        }
        self.view = view;
        Ok(drawn)
    }

    /// Draws several meshes.
    ///
    /// # Errors
    /// As [`Canvas::draw_mesh`].
    pub fn draw_meshes(&mut self, meshes: &[MeshRef<'_>]) -> Result<usize, RenderError> {
        let mut n = 0;
        for m in meshes {
            n += self.draw_mesh(m.vertices, m.faces, m.color)?;
        }
        Ok(n)
    }

    /// Draws line segments between `points[s[0]]` and `points[s[1]]` (e.g. a skeleton's
    /// bones), with round caps.
    ///
    /// # Errors
    /// [`RenderError::IndexOutOfRange`] if a segment refers to a missing point.
    pub fn draw_segments(
        &mut self,
        points: &[Vec3],
        segments: &[[u32; 2]],
        stroke: Stroke,
    ) -> Result<(), RenderError> {
        check_indices(segments.iter().map(|s| s.as_slice()), points.len())?;
        for s in segments {
            self.draw_line(points[s[0] as usize], points[s[1] as usize], stroke);
        }
        Ok(())
    }

    /// Draws a polyline through `points` in order (e.g. a pelvis path).
    pub fn draw_polyline(&mut self, points: &[Vec3], stroke: Stroke) {
        for w in points.windows(2) {
            self.draw_line(w[0], w[1], stroke);
        }
    }

    /// Draws each point as a round dot of diameter `stroke.width_px` (e.g. markers, joints).
    pub fn draw_points(&mut self, points: &[Vec3], stroke: Stroke) {
        let r = 0.5 * stroke.width_px.max(0.0) as f64 * self.ss as f64;
        for &p in points {
            if !p.is_finite() {
                continue;
            }
            let v = self.camera.to_view(p);
            if v.depth < self.camera.near {
                continue;
            }
            let s = self.to_screen(v, LINE_DEPTH_BIAS);
            self.fill_disk(s, r.max(0.5), stroke);
        }
    }

    /// One line segment.
    pub fn draw_line(&mut self, a: Vec3, b: Vec3, stroke: Stroke) {
        if !(a.is_finite() && b.is_finite()) {
            return;
        }
        let near = self.camera.near;
        let (mut va, mut vb) = (self.camera.to_view(a), self.camera.to_view(b));
        if va.depth < near && vb.depth < near {
            return;
        }
        if va.depth < near {
            va = lerp_view(vb, va, (vb.depth - near) / (vb.depth - va.depth));
        } else if vb.depth < near {
            vb = lerp_view(va, vb, (va.depth - near) / (va.depth - vb.depth));
        }
        let (sa, sb) = (
            self.to_screen(va, LINE_DEPTH_BIAS),
            self.to_screen(vb, LINE_DEPTH_BIAS),
        );
        let half = (0.5 * stroke.width_px.max(0.0) as f64 * self.ss as f64).max(0.5);
        let (dx, dy) = (sb.x - sa.x, sb.y - sa.y);
        let len = (dx * dx + dy * dy).sqrt();
        if len > 1e-9 && len.is_finite() {
            let (nx, ny) = (-dy / len * half, dx / len * half);
            let p = |s: ScreenVertex, sign: f64| ScreenVertex {
                x: s.x + sign * nx,
                y: s.y + sign * ny,
                key: s.key,
            };
            let (a0, a1, b0, b1) = (p(sa, 1.0), p(sa, -1.0), p(sb, 1.0), p(sb, -1.0));
            self.fill_triangle([a0, b0, b1], stroke.color, stroke.depth_test);
            self.fill_triangle([a0, b1, a1], stroke.color, stroke.depth_test);
        }
        self.fill_disk(sa, half, stroke);
        self.fill_disk(sb, half, stroke);
    }

    /// Resolves supersampling into the output image.
    pub fn to_image(&self) -> Image {
        let mut img = Image::new(self.w, self.h, [0, 0, 0]);
        let ss = self.ss as usize;
        let n = (ss * ss) as u32;
        for y in 0..self.h as usize {
            for x in 0..self.w as usize {
                let mut acc = [0u32; 3];
                for sy in 0..ss {
                    let row = (y * ss + sy) * self.iw as usize;
                    for sx in 0..ss {
                        let c = self.color[row + x * ss + sx];
                        for (a, &ck) in acc.iter_mut().zip(&c) {
                            *a += ck as u32;
                        }
                    }
                }
                let i = (y * self.w as usize + x) * 4;
                for (o, a) in img.rgba[i..i + 3].iter_mut().zip(acc) {
                    *o = ((a + n / 2) / n) as u8;
                }
            }
        }
        img
    }

    /// Consumes the canvas and returns the output image.
    pub fn finish(self) -> Image {
        self.to_image()
    }

    fn to_screen(&self, v: ViewPoint, bias: f32) -> ScreenVertex {
        let (x, y) = self.camera.view_to_screen(v, self.scale, self.iw, self.ih);
        let d = (v.depth - bias).max(0.5 * self.camera.near);
        ScreenVertex {
            x,
            y,
            key: self.camera.depth_key(if bias > 0.0 { d } else { v.depth }),
        }
    }

    /// Clips a camera-space triangle against the near plane and fills the pieces.
    fn clip_and_fill(
        &mut self,
        tri: [ViewPoint; 3],
        col: [u8; 3],
        bias: f32,
        depth_test: bool,
    ) -> usize {
        let near = self.camera.near;
        let inside = tri.map(|v| v.depth >= near);
        if inside.iter().all(|&i| i) {
            let s = tri.map(|v| self.to_screen(v, bias));
            self.fill_triangle(s, col, depth_test);
            return 1;
        }
        if !inside.iter().any(|&i| i) {
            return 0;
        }
        let mut poly: [Option<ViewPoint>; 4] = [None; 4];
        let mut n = 0;
        for i in 0..3 {
            let (cur, nxt) = (tri[i], tri[(i + 1) % 3]);
            let (ci, ni) = (inside[i], inside[(i + 1) % 3]);
            if ci {
                poly[n] = Some(cur);
                n += 1;
            }
            if ci != ni {
                let t = (cur.depth - near) / (cur.depth - nxt.depth);
                poly[n] = Some(lerp_view(cur, nxt, t));
                n += 1;
            }
        }
        let pts: Vec<ScreenVertex> = poly[..n]
            .iter()
            .flatten()
            .map(|&v| self.to_screen(v, bias))
            .collect();
        let mut count = 0;
        for k in 1..pts.len().saturating_sub(1) {
            self.fill_triangle([pts[0], pts[k], pts[k + 1]], col, depth_test);
            count += 1;
        }
        count
    }

    /// Fills a screen-space triangle (either winding) with the top-left rule at pixel centres.
    fn fill_triangle(&mut self, p: [ScreenVertex; 3], col: [u8; 3], depth_test: bool) {
        let [p0, mut p1, mut p2] = p;
        let mut area = (p1.x - p0.x) * (p2.y - p0.y) - (p1.y - p0.y) * (p2.x - p0.x);
        if !(area.is_finite() && area != 0.0) {
            return;
        }
        if area < 0.0 {
            std::mem::swap(&mut p1, &mut p2);
            area = -area;
        }
        let (iw, ih) = (self.iw as i64, self.ih as i64);
        let minx = p0.x.min(p1.x).min(p2.x);
        let maxx = p0.x.max(p1.x).max(p2.x);
        let miny = p0.y.min(p1.y).min(p2.y);
        let maxy = p0.y.max(p1.y).max(p2.y);
        let x0 = ((minx - 0.5).ceil().max(0.0) as i64).min(iw);
        let x1 = ((maxx - 0.5).floor().min((iw - 1) as f64) as i64).max(-1);
        let y0 = ((miny - 0.5).ceil().max(0.0) as i64).min(ih);
        let y1 = ((maxy - 0.5).floor().min((ih - 1) as f64) as i64).max(-1);
        if x0 > x1 || y0 > y1 {
            return;
        }
        // Edge e_i is opposite vertex i; E(p) > 0 inside. Weight of vertex i is E_i / area.
        let edges = [(p1, p2), (p2, p0), (p0, p1)];
        let mut dxs = [0.0f64; 3];
        let mut dys = [0.0f64; 3];
        let mut row = [0.0f64; 3];
        let mut top_left = [false; 3];
        let (cx, cy) = (x0 as f64 + 0.5, y0 as f64 + 0.5);
        for (i, (a, b)) in edges.iter().enumerate() {
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            dxs[i] = dx;
            dys[i] = dy;
            row[i] = dx * (cy - a.y) - dy * (cx - a.x);
            top_left[i] = dy < 0.0 || (dy == 0.0 && dx > 0.0);
        }
        let inv = 1.0 / area;
        let keys = [p0.key as f64, p1.key as f64, p2.key as f64];
        let passes = |e: f64, tl: bool| e > 0.0 || (e == 0.0 && tl);
        for y in y0..=y1 {
            // Each edge function is affine in x along the row: e_k(x) = row_k - dy_k (x - x0).
            // Narrow the scan to the span where all three can pass (one pixel of slack on
            // each side; the exact test below decides).
            let (mut lo, mut hi) = (x0, x1);
            let mut empty = false;
            for k in 0..3 {
                let dy = dys[k];
                if dy > 0.0 {
                    let lim = x0 as f64 + row[k] / dy;
                    hi = hi.min(lim.floor() as i64 + 1);
                } else if dy < 0.0 {
                    let lim = x0 as f64 + row[k] / dy;
                    lo = lo.max(lim.ceil() as i64 - 1);
                } else if !passes(row[k], top_left[k]) {
                    empty = true;
                }
            }
            if !empty && lo <= hi {
                let base = y as usize * self.iw as usize;
                for x in lo..=hi {
                    let dx = (x - x0) as f64;
                    let e = [
                        row[0] - dys[0] * dx,
                        row[1] - dys[1] * dx,
                        row[2] - dys[2] * dx,
                    ];
                    if passes(e[0], top_left[0])
                        && passes(e[1], top_left[1])
                        && passes(e[2], top_left[2])
                    {
                        let key = ((e[0] * keys[0] + e[1] * keys[1] + e[2] * keys[2]) * inv) as f32;
                        let i = base + x as usize;
                        if !depth_test {
                            self.color[i] = col;
                        } else if key > self.depth[i] {
                            self.depth[i] = key;
                            self.color[i] = col;
                        }
                    }
                }
            }
            for k in 0..3 {
                row[k] += dxs[k];
            }
        }
    }

    /// Fills a disk of radius `r` internal pixels at constant depth.
    fn fill_disk(&mut self, c: ScreenVertex, r: f64, stroke: Stroke) {
        if !(c.x.is_finite() && c.y.is_finite() && r.is_finite()) {
            return;
        }
        let (iw, ih) = (self.iw as i64, self.ih as i64);
        let x0 = ((c.x - r - 0.5).ceil().max(0.0) as i64).min(iw);
        let x1 = ((c.x + r - 0.5).floor().min((iw - 1) as f64) as i64).max(-1);
        let y0 = ((c.y - r - 0.5).ceil().max(0.0) as i64).min(ih);
        let y1 = ((c.y + r - 0.5).floor().min((ih - 1) as f64) as i64).max(-1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - c.x, y as f64 + 0.5 - c.y);
                if dx * dx + dy * dy > r * r {
                    continue;
                }
                let i = y as usize * self.iw as usize + x as usize;
                if !stroke.depth_test {
                    self.color[i] = stroke.color;
                } else if c.key > self.depth[i] {
                    self.depth[i] = c.key;
                    self.color[i] = stroke.color;
                }
            }
        }
    }
}

/// Renders meshes through one camera into a `w x h` image.
///
/// # Errors
/// As [`Canvas::draw_mesh`].
pub fn render(
    meshes: &[MeshRef<'_>],
    camera: Camera,
    w: u32,
    h: u32,
    options: RenderOptions,
) -> Result<Image, RenderError> {
    let mut canvas = Canvas::new(w, h, camera, options);
    canvas.draw_meshes(meshes)?;
    Ok(canvas.finish())
}

fn lerp_view(a: ViewPoint, b: ViewPoint, t: f32) -> ViewPoint {
    ViewPoint {
        x: a.x + (b.x - a.x) * t,
        y: a.y + (b.y - a.y) * t,
        depth: a.depth + (b.depth - a.depth) * t,
    }
}

fn check_indices<'a>(
    elements: impl Iterator<Item = &'a [u32]>,
    count: usize,
) -> Result<(), RenderError> {
    for (element, e) in elements.enumerate() {
        if let Some(&index) = e.iter().find(|&&i| i as usize >= count) {
            return Err(RenderError::IndexOutOfRange {
                element,
                index,
                count,
            });
        }
    }
    Ok(())
}
