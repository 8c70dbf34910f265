//! Typed errors of the Vulkan compute layer.

use ash::vk;

/// Everything that can go wrong between dip and a Vulkan device.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// The Vulkan loader library (libvulkan.so.1) could not be opened: no Vulkan on this machine.
    #[error("no Vulkan: cannot load the Vulkan loader: {0}")]
    NoLoader(String),
    /// The loader works but no physical device offers a compute queue.
    #[error("no Vulkan device with a compute queue{0}")]
    NoDevice(String),
    /// A Vulkan call returned an error code.
    #[error("Vulkan call failed: {0}")]
    Vk(#[from] vk::Result),
    /// No memory type can hold a host-visible, coherent buffer.
    #[error("no host-visible coherent memory type for a {bytes}-byte buffer")]
    NoMemoryType {
        /// Requested size in bytes.
        bytes: u64,
    },
    /// A storage buffer would exceed the device's `maxStorageBufferRange`.
    #[error("buffer of {bytes} bytes exceeds the device's maxStorageBufferRange of {max} bytes")]
    BufferTooLarge {
        /// Requested size in bytes.
        bytes: u64,
        /// The device limit.
        max: u64,
    },
    /// An embedded SPIR-V module could not be read.
    #[error("kernel {name}: invalid SPIR-V: {source}")]
    Spirv {
        /// Kernel (shader file stem).
        name: &'static str,
        /// The reader's error.
        source: std::io::Error,
    },
    /// Two sizes that must agree do not (buffer lengths, counts).
    #[error("size mismatch for {what}: expected {expected}, got {got}")]
    SizeMismatch {
        /// What was being checked.
        what: &'static str,
        /// The size required.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// Input values a kernel cannot handle (empty grid, too many workgroups, ...).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// More dispatches were recorded into one submission than the descriptor pool holds.
    #[error("more than {0} dispatches in one submission")]
    TooManyDispatches(u32),
}

/// Result alias for the GPU layer.
pub type GpuResult<T> = Result<T, GpuError>;
