//! The scene as the rewards see it: signed distance, its gradient, the floor.
use glam::Vec3;
/// A signed distance field of the room (positive outside objects) plus the floor height.
pub trait SceneField {
    /// Signed distance at `p` (metres).
    fn sdf(&self, p: Vec3) -> f32;
    /// Signed distance and its gradient at `p`.
    fn sdf_grad(&self, p: Vec3) -> (f32, Vec3);
    /// Height of the floor (z, metres).
    fn floor_height(&self) -> f32;
    /// Batch evaluation; the default loops over `sdf_grad`.
    fn sdf_batch(&self, points: &[Vec3], out_d: &mut [f32], out_g: &mut [Vec3]) {
        for ((p, d), g) in points.iter().zip(out_d.iter_mut()).zip(out_g.iter_mut()) {
            let (v, gr) = self.sdf_grad(*p);
            *d = v;
            *g = gr;
        }
    }
}
