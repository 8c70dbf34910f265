//! Vulkan compute through ash: context, typed buffers, kernels, and the scene kernels
//! (SDF sampling, rewards, SDF bake) with their CPU references.
//!
//! The Vulkan loader is opened at run time (`ash::Entry::load`), so a machine without
//! libvulkan runs and gets [`GpuError::NoLoader`] instead of a crash.

pub mod backend;
pub mod bake;
pub mod buffer;
pub mod context;
pub mod error;
pub mod kernel;
pub mod layout;
pub mod reference;
pub mod rewards;
pub mod sdf;
pub mod shaders;

pub use backend::{BackendChoice, BackendKind, SceneCompute, VulkanScene};
pub use bake::{BakeStats, NodeRegion, SdfBaker};
pub use buffer::{BufferRef, GpuBuffer};
pub use context::{DeviceInfo, DeviceKind, GpuContext, Recorder, SubmitTiming};
pub use error::{GpuError, GpuResult};
pub use kernel::ComputeKernel;
pub use rewards::{RewardBatch, RewardConfig, RewardKernel, RewardOutput};
pub use sdf::{GpuGrid, GridDesc, SdfSampler};
