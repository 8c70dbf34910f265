//! The dense SDF grid on the device and trilinear sampling of it (`shaders/sdf_sample.wgsl`).

use super::buffer::GpuBuffer;
use super::context::{GpuContext, SubmitTiming};
use super::error::{GpuError, GpuResult};
use super::kernel::ComputeKernel;
use super::layout::SampleParams;
use super::shaders;

/// Workgroup size of the per-point kernels.
pub(crate) const POINT_WG: u32 = 64;

/// Geometry of a dense grid: node (0,0,0) at `origin`, spacing `h`, `dims` nodes per axis,
/// stored x fastest (`index = x + nx * (y + ny * z)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridDesc {
    /// World position of node (0,0,0), metres.
    pub origin: [f32; 3],
    /// Node spacing (voxel size), metres.
    pub h: f32,
    /// Node counts along x, y, z.
    pub dims: [u32; 3],
}

impl GridDesc {
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// True when the grid has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks what the kernels need: at least 2 nodes per axis, finite origin, h > 0.
    ///
    /// # Errors
    /// [`GpuError::InvalidInput`] describing the problem.
    pub fn validate(&self) -> GpuResult<()> {
        if self.dims.iter().any(|&d| d < 2) {
            return Err(GpuError::InvalidInput(format!(
                "grid needs at least 2 nodes per axis, got {:?}",
                self.dims
            )));
        }
        if !(self.h.is_finite() && self.h > 0.0) || self.origin.iter().any(|o| !o.is_finite()) {
            return Err(GpuError::InvalidInput(format!(
                "grid origin {:?} / spacing {} must be finite with spacing > 0",
                self.origin, self.h
            )));
        }
        if self.len() > u32::MAX as usize {
            return Err(GpuError::InvalidInput(format!(
                "grid {:?} has more than 2^32 nodes",
                self.dims
            )));
        }
        Ok(())
    }

    pub(crate) fn origin_h(&self) -> [f32; 4] {
        [self.origin[0], self.origin[1], self.origin[2], self.h]
    }
}

/// An SDF grid resident on the device.
#[derive(Debug)]
pub struct GpuGrid {
    desc: GridDesc,
    values: GpuBuffer<f32>,
}

impl GpuGrid {
    /// A grid of `desc` with every value set to `fill`.
    ///
    /// # Errors
    /// An invalid description or a buffer allocation failure.
    pub fn filled(ctx: &GpuContext, desc: GridDesc, fill: f32) -> GpuResult<Self> {
        desc.validate()?;
        let mut values = GpuBuffer::zeroed(ctx, desc.len())?;
        values.as_mut_slice().fill(fill);
        Ok(Self { desc, values })
    }

    /// A grid holding a copy of `values` (x fastest).
    ///
    /// # Errors
    /// An invalid description, `values.len()` different from the node count, or an
    /// allocation failure.
    pub fn from_values(ctx: &GpuContext, desc: GridDesc, values: &[f32]) -> GpuResult<Self> {
        desc.validate()?;
        if values.len() != desc.len() {
            return Err(GpuError::SizeMismatch {
                what: "grid values",
                expected: desc.len(),
                got: values.len(),
            });
        }
        Ok(Self {
            desc,
            values: GpuBuffer::from_slice(ctx, values)?,
        })
    }

    /// The grid geometry.
    pub fn desc(&self) -> &GridDesc {
        &self.desc
    }

    /// The node values as last written (by the host or a completed bake).
    pub fn values(&self) -> &[f32] {
        self.values.as_slice()
    }

    /// Mutable node values (host side); visible to the next submission.
    pub fn values_mut(&mut self) -> &mut [f32] {
        self.values.as_mut_slice()
    }

    pub(crate) fn buffer(&self) -> &GpuBuffer<f32> {
        &self.values
    }
}

/// Grows `buf` to at least `len` elements (reallocating only when it is too small).
pub(crate) fn ensure_len<T: bytemuck::Pod>(
    ctx: &GpuContext,
    buf: &mut GpuBuffer<T>,
    len: usize,
) -> GpuResult<()> {
    if buf.len() < len {
        *buf = GpuBuffer::zeroed(ctx, len)?;
    }
    Ok(())
}

/// Trilinear SDF value and gradient for batches of points.
#[derive(Debug)]
pub struct SdfSampler {
    kernel: ComputeKernel,
    points: GpuBuffer<f32>,
    out: GpuBuffer<[f32; 4]>,
}

impl SdfSampler {
    /// Builds the kernel; buffers grow to the largest batch seen.
    ///
    /// # Errors
    /// Pipeline creation failure.
    pub fn new(ctx: &GpuContext) -> GpuResult<Self> {
        let kernel = ComputeKernel::new(
            ctx,
            "sdf_sample",
            shaders::SDF_SAMPLE,
            "main",
            3,
            std::mem::size_of::<SampleParams>() as u32,
        )?;
        Ok(Self {
            kernel,
            points: GpuBuffer::zeroed(ctx, 3 * 1024)?,
            out: GpuBuffer::zeroed(ctx, 1024)?,
        })
    }

    /// Samples `grid` at `points`; `out[i]` = (sdf, d sdf/dx, d sdf/dy, d sdf/dz).
    ///
    /// # Errors
    /// `out.len() != points.len()`, a batch too large for one dispatch, or a Vulkan error.
    pub fn sample(
        &mut self,
        ctx: &mut GpuContext,
        grid: &GpuGrid,
        points: &[[f32; 3]],
        out: &mut [[f32; 4]],
    ) -> GpuResult<SubmitTiming> {
        if out.len() != points.len() {
            return Err(GpuError::SizeMismatch {
                what: "sample output",
                expected: points.len(),
                got: out.len(),
            });
        }
        let n = u32::try_from(points.len())
            .map_err(|_| GpuError::InvalidInput(format!("{} points in one batch", points.len())))?;
        ensure_len(ctx, &mut self.points, 3 * points.len())?;
        ensure_len(ctx, &mut self.out, points.len())?;
        self.points.write(bytemuck::cast_slice(points))?;
        let d = grid.desc();
        let params = SampleParams {
            origin_h: d.origin_h(),
            dims_count: [d.dims[0], d.dims[1], d.dims[2], n],
        };
        let groups = n.div_ceil(POINT_WG);
        let (kernel, pts, o) = (&self.kernel, &self.points, &self.out);
        let timing = ctx.submit(|rec| {
            rec.dispatch(
                kernel,
                &[grid.buffer().binding(), pts.binding(), o.binding()],
                bytemuck::bytes_of(&params),
                [groups, 1, 1],
            )
        })?;
        out.copy_from_slice(&self.out.as_slice()[..points.len()]);
        Ok(timing)
    }
}
