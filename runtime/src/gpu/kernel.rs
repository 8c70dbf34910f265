//! Compute pipelines built from the embedded SPIR-V (see `shaders.rs`).

use std::ffi::CString;
use std::sync::Arc;

use ash::vk;

use super::context::{GpuContext, MAX_BINDINGS, Shared};
use super::error::{GpuError, GpuResult};

/// One compute entry point with `bindings` storage buffers (set 0, bindings 0..) and
/// `push_size` bytes of push constants (WGSL `var<immediate>`).
pub struct ComputeKernel {
    shared: Arc<Shared>,
    name: &'static str,
    set_layout: vk::DescriptorSetLayout,
    pipeline_layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    bindings: u32,
    push_size: u32,
}

impl std::fmt::Debug for ComputeKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComputeKernel")
            .field("name", &self.name)
            .field("bindings", &self.bindings)
            .field("push_size", &self.push_size)
            .finish_non_exhaustive()
    }
}

impl ComputeKernel {
    /// Builds the pipeline for `entry` in the SPIR-V module `spirv` (bytes, little endian).
    ///
    /// # Errors
    /// Invalid SPIR-V bytes, too many bindings, a push-constant block that is not a multiple
    /// of 4 bytes or exceeds the device limit, or a Vulkan error (e.g. unknown entry point).
    pub fn new(
        ctx: &GpuContext,
        name: &'static str,
        spirv: &[u8],
        entry: &str,
        bindings: u32,
        push_size: u32,
    ) -> GpuResult<Self> {
        if bindings > MAX_BINDINGS {
            return Err(GpuError::InvalidInput(format!(
                "kernel {name}: {bindings} bindings exceed the maximum {MAX_BINDINGS}"
            )));
        }
        if push_size % 4 != 0 || push_size > 128 {
            return Err(GpuError::InvalidInput(format!(
                "kernel {name}: push constants of {push_size} bytes (must be a multiple of 4, <= 128)"
            )));
        }
        let words = ash::util::read_spv(&mut std::io::Cursor::new(spirv))
            .map_err(|source| GpuError::Spirv { name, source })?;
        let entry_c = CString::new(entry).map_err(|_| {
            GpuError::InvalidInput(format!("kernel {name}: entry point name has a NUL"))
        })?;
        let shared = ctx.shared().clone();
        let d = &shared.device;
        let layout_bindings: Vec<vk::DescriptorSetLayoutBinding<'_>> = (0..bindings)
            .map(|i| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        // SAFETY: valid create infos; on error every object created so far is destroyed.
        unsafe {
            let module =
                d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)?;
            let set_layout = match d.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings),
                None,
            ) {
                Ok(l) => l,
                Err(e) => {
                    d.destroy_shader_module(module, None);
                    return Err(e.into());
                }
            };
            let ranges = [vk::PushConstantRange {
                stage_flags: vk::ShaderStageFlags::COMPUTE,
                offset: 0,
                size: push_size,
            }];
            let set_layouts = [set_layout];
            let mut pl_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
            if push_size > 0 {
                pl_info = pl_info.push_constant_ranges(&ranges);
            }
            let pipeline_layout = match d.create_pipeline_layout(&pl_info, None) {
                Ok(l) => l,
                Err(e) => {
                    d.destroy_descriptor_set_layout(set_layout, None);
                    d.destroy_shader_module(module, None);
                    return Err(e.into());
                }
            };
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(&entry_c);
            let info = [vk::ComputePipelineCreateInfo::default()
                .stage(stage)
                .layout(pipeline_layout)];
            let created = d.create_compute_pipelines(vk::PipelineCache::null(), &info, None);
            d.destroy_shader_module(module, None);
            let pipeline = match created {
                Ok(p) => p[0],
                Err((_, e)) => {
                    d.destroy_pipeline_layout(pipeline_layout, None);
                    d.destroy_descriptor_set_layout(set_layout, None);
                    return Err(e.into());
                }
            };
            Ok(Self {
                shared,
                name,
                set_layout,
                pipeline_layout,
                pipeline,
                bindings,
                push_size,
            })
        }
    }

    /// The kernel's name (for errors and logs).
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Number of storage-buffer bindings.
    pub fn bindings(&self) -> u32 {
        self.bindings
    }

    /// Push-constant bytes.
    pub fn push_size(&self) -> u32 {
        self.push_size
    }

    pub(crate) fn set_layout(&self) -> vk::DescriptorSetLayout {
        self.set_layout
    }

    pub(crate) fn pipeline_layout(&self) -> vk::PipelineLayout {
        self.pipeline_layout
    }

    pub(crate) fn pipeline(&self) -> vk::Pipeline {
        self.pipeline
    }
}

impl Drop for ComputeKernel {
    fn drop(&mut self) {
        // SAFETY: no submission using this pipeline is in flight (submit waits).
        unsafe {
            let d = &self.shared.device;
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.pipeline_layout, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
