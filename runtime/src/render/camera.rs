//! Cameras: look-at pose plus a perspective or orthographic projection.
//!
//! World convention (the dip world): metres, z up, the body faces +y, its right side
//! towards +x. Screen convention: x to the right, y down, pixel centres at `i + 0.5`.

use glam::Vec3;

/// How the camera projects onto the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Pinhole camera with a vertical field of view in radians.
    Perspective {
        /// Vertical field of view (radians).
        fov_y: f32,
    },
    /// Parallel projection showing `height` metres from the bottom to the top of the image.
    Orthographic {
        /// World height (metres) spanned by the image's rows.
        height: f32,
    },
}

/// A camera: position, orthonormal view basis and projection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position (world).
    pub eye: Vec3,
    /// Unit view direction (world), from the eye towards the target.
    pub forward: Vec3,
    /// Unit screen-right direction (world).
    pub right: Vec3,
    /// Unit screen-up direction (world), orthogonal to `forward` and `right`.
    pub up: Vec3,
    /// Projection.
    pub projection: Projection,
    /// Near clipping distance along `forward` (metres); geometry closer is clipped.
    pub near: f32,
}

/// A point in camera space: `x` right, `y` up, `depth` along the view direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPoint {
    /// Right coordinate (metres).
    pub x: f32,
    /// Up coordinate (metres).
    pub y: f32,
    /// Distance in front of the eye along the view direction (metres).
    pub depth: f32,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with `up` giving the screen's up direction
    /// (it need not be orthogonal to the view direction, only not parallel to it; if it
    /// is parallel, world +y or +x is used instead). Near plane 0.01 m.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3, projection: Projection) -> Camera {
        let forward = (target - eye).try_normalize().unwrap_or(Vec3::NEG_Y);
        let mut right = forward.cross(up);
        if right.length_squared() < 1e-12 {
            right = forward.cross(Vec3::Y);
            if right.length_squared() < 1e-12 {
                right = forward.cross(Vec3::X);
            }
        }
        let right = right.normalize();
        let up = right.cross(forward);
        Camera {
            eye,
            forward,
            right,
            up,
            projection,
            near: 0.01,
        }
    }

    /// The same camera with another near-plane distance.
    pub fn with_near(mut self, near: f32) -> Camera {
        self.near = near;
        self
    }

    /// A view of the front of a body standing at `target`: the eye at `target + distance * y`
    /// looking towards -y, z up (so the body's right side, +x, is on the image's left).
    pub fn front(target: Vec3, distance: f32, projection: Projection) -> Camera {
        Camera::look_at(target + Vec3::Y * distance, target, Vec3::Z, projection)
    }

    /// A view of the right side of a body at `target`: the eye at `target + distance * x`
    /// looking towards -x, z up (the body's front, +y, is on the image's right).
    pub fn side(target: Vec3, distance: f32, projection: Projection) -> Camera {
        Camera::look_at(target + Vec3::X * distance, target, Vec3::Z, projection)
    }

    /// A view from above: the eye at `target + distance * z` looking down, +y up on screen.
    pub fn top(target: Vec3, distance: f32, projection: Projection) -> Camera {
        Camera::look_at(target + Vec3::Z * distance, target, Vec3::Y, projection)
    }

    /// An orthographic camera looking along `view_dir` that frames the box `[min, max]`
    /// (with `margin` as a fraction of its size on each side) in an image of aspect
    /// `width / height`, with `up` as the screen's up direction.
    pub fn ortho_fit(
        min: Vec3,
        max: Vec3,
        view_dir: Vec3,
        up: Vec3,
        aspect: f32,
        margin: f32,
    ) -> Camera {
        let center = (min + max) * 0.5;
        let radius = ((max - min) * 0.5).length().max(1e-3);
        let dir = view_dir.try_normalize().unwrap_or(Vec3::NEG_Y);
        let probe = Camera::look_at(
            center - dir * 2.0 * radius,
            center,
            up,
            Projection::Orthographic { height: 1.0 },
        );
        // Extent of the box's corners on the screen axes.
        let (mut hx, mut hy) = (0.0f32, 0.0f32);
        for i in 0..8 {
            let c = Vec3::new(
                if i & 1 == 0 { min.x } else { max.x },
                if i & 2 == 0 { min.y } else { max.y },
                if i & 4 == 0 { min.z } else { max.z },
            ) - center;
            hx = hx.max(c.dot(probe.right).abs());
            hy = hy.max(c.dot(probe.up).abs());
        }
        let aspect = if aspect > 0.0 { aspect } else { 1.0 };
        let height = (2.0 * hy).max(2.0 * hx / aspect).max(1e-3) * (1.0 + 2.0 * margin);
        Camera {
            projection: Projection::Orthographic { height },
            ..probe
        }
    }

    /// An orbit camera around `target`: `yaw` radians about z measured from +y (so yaw 0 is
    /// the front view), `pitch` radians above the horizontal, at `distance`.
    pub fn orbit(
        target: Vec3,
        yaw: f32,
        pitch: f32,
        distance: f32,
        projection: Projection,
    ) -> Camera {
        let dir = Vec3::new(
            yaw.sin() * pitch.cos(),
            yaw.cos() * pitch.cos(),
            pitch.sin(),
        );
        Camera::look_at(target + dir * distance, target, Vec3::Z, projection)
    }

    /// World point in camera space.
    pub fn to_view(&self, p: Vec3) -> ViewPoint {
        let d = p - self.eye;
        ViewPoint {
            x: d.dot(self.right),
            y: d.dot(self.up),
            depth: d.dot(self.forward),
        }
    }

    /// Pixels per metre at unit depth (perspective) or everywhere (orthographic), for an
    /// image `h` pixels tall.
    pub fn scale(&self, h: u32) -> f32 {
        match self.projection {
            Projection::Perspective { fov_y } => 0.5 * h as f32 / (0.5 * fov_y).tan(),
            Projection::Orthographic { height } => h as f32 / height,
        }
    }

    /// Screen position `(x, y)` in pixels of a world point, for a `w x h` image, or `None`
    /// if it lies closer than the near plane.
    pub fn project(&self, p: Vec3, w: u32, h: u32) -> Option<(f32, f32)> {
        let v = self.to_view(p);
        if v.depth < self.near {
            return None;
        }
        let (sx, sy) = self.view_to_screen(v, self.scale(h), w, h);
        Some((sx as f32, sy as f32))
    }

    pub(crate) fn is_perspective(&self) -> bool {
        matches!(self.projection, Projection::Perspective { .. })
    }

    /// Screen position of a camera-space point with depth >= near.
    pub(crate) fn view_to_screen(&self, v: ViewPoint, scale: f32, w: u32, h: u32) -> (f64, f64) {
        let (x, y) = if self.is_perspective() {
            (v.x / v.depth, v.y / v.depth)
        } else {
            (v.x, v.y)
        };
        (
            0.5 * w as f64 + (scale * x) as f64,
            0.5 * h as f64 - (scale * y) as f64,
        )
    }

    /// Depth key that is affine in screen space: larger is nearer (1/depth for perspective,
    /// -depth for orthographic).
    pub(crate) fn depth_key(&self, depth: f32) -> f32 {
        if self.is_perspective() {
            1.0 / depth
        } else {
            -depth
        }
    }
}
