//! Ready-made figure layouts: front and side views of a body with its skeleton.

use glam::Vec3;

use super::{Camera, Canvas, Image, MeshRef, RenderError, RenderOptions, Stroke, grid};

/// Bone segments `[parent, child]` of a skeleton given by parent indices (-1 = root).
pub fn skeleton_segments(parents: &[i8]) -> Vec<[u32; 2]> {
    parents
        .iter()
        .enumerate()
        .filter(|&(j, &p)| p >= 0 && (p as usize) < parents.len() && p as usize != j)
        .map(|(j, &p)| [p as u32, j as u32])
        .collect()
}

/// A skeleton overlay: joint positions and parents, drawn as lines and dots on top.
#[derive(Clone, Copy, Debug)]
pub struct SkeletonRef<'a> {
    /// Joint positions (world).
    pub joints: &'a [Vec3],
    /// Parent of each joint (-1 for the root).
    pub parents: &'a [i8],
}

/// Orthographic front (from +y, the direction the body faces) and side (from +x, the body's
/// right) views, each `w x h`, framing all meshes (and the skeleton), side by side with
/// "FRONT" / "SIDE" labels; the skeleton, if given, is drawn over the meshes.
///
/// # Errors
/// [`RenderError::IndexOutOfRange`] for a mesh face or a parent index out of range.
pub fn front_side_views(
    meshes: &[MeshRef<'_>],
    skeleton: Option<SkeletonRef<'_>>,
    w: u32,
    h: u32,
    options: RenderOptions,
) -> Result<Image, RenderError> {
    let mut lo = Vec3::INFINITY;
    let mut hi = Vec3::NEG_INFINITY;
    let all = meshes
        .iter()
        .flat_map(|m| m.vertices.iter())
        .chain(skeleton.iter().flat_map(|s| s.joints.iter()));
    for &p in all.filter(|p| p.is_finite()) {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if lo.x > hi.x {
        (lo, hi) = (Vec3::splat(-1.0), Vec3::splat(1.0));
    }
    let aspect = w.max(1) as f32 / h.max(1) as f32;
    let mut tiles = Vec::with_capacity(2);
    for dir in [Vec3::NEG_Y, Vec3::NEG_X] {
        let cam = Camera::ortho_fit(lo, hi, dir, Vec3::Z, aspect, 0.05);
        let mut c = Canvas::new(w, h, cam, options);
        c.draw_meshes(meshes)?;
        if let Some(s) = skeleton {
            let segs = skeleton_segments(s.parents);
            c.draw_segments(s.joints, &segs, Stroke::new([30, 60, 200], 2.5).on_top())?;
            c.draw_points(s.joints, Stroke::new([200, 30, 30], 6.0).on_top());
        }
        tiles.push(c.finish());
    }
    Ok(grid(&tiles, 2, &["FRONT", "SIDE"], 4, [255, 255, 255]))
}
