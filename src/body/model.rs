//! The body model data: rest pose, mesh, skinning, markers and named vertex sets.
//!
//! Coordinates: metres, z up, floor at z = 0 in the rest pose, body facing +y, its right
//! side towards +x. Filled from the committed asset by [`super::asset`].

use glam::Vec3;

use super::skeleton::NUM_JOINTS;

/// Number of surface markers (placed like the SSM2 set).
pub const NUM_MARKERS: usize = 67;
/// Skin influences kept per vertex.
pub const MAX_INFLUENCES: usize = 4;

/// One vertex's skinning: up to [`MAX_INFLUENCES`] (joint, weight), weights sum to 1,
/// unused slots have weight 0 (and joint 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Skin {
    /// Joint indices.
    pub joints: [u8; MAX_INFLUENCES],
    /// Weights, summing to 1.
    pub weights: [f32; MAX_INFLUENCES],
}

/// A named set of mesh vertices (feet, gluteus, back...).
#[derive(Clone, Debug, PartialEq)]
pub struct VertexSet {
    /// Set name, e.g. `left_heel`.
    pub name: String,
    /// Vertex indices into [`BodyModel::vertices`].
    pub vertices: Vec<u32>,
}

/// The dip body: a CC0 MakeHuman body on the 22-joint skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyModel {
    /// Asset format version.
    pub version: u32,
    /// Rest-pose joint centres (world, metres).
    pub rest_joints: [Vec3; NUM_JOINTS],
    /// Rest-pose mesh vertices (world, metres).
    pub vertices: Vec<Vec3>,
    /// Triangles (indices into `vertices`).
    pub faces: Vec<[u32; 3]>,
    /// Skinning per vertex.
    pub skin: Vec<Skin>,
    /// Marker names, in marker order.
    pub marker_names: Vec<String>,
    /// Vertex index of each marker.
    pub markers: [u32; NUM_MARKERS],
    /// Named vertex sets: at least `left_heel`, `left_toe`, `right_heel`, `right_toe`,
    /// `gluteus`, `back`.
    pub vertex_sets: Vec<VertexSet>,
}

impl BodyModel {
    /// The named vertex set, if present.
    pub fn vertex_set(&self, name: &str) -> Option<&VertexSet> {
        self.vertex_sets.iter().find(|s| s.name == name)
    }
}
