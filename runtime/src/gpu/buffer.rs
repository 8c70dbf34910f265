//! Typed storage buffers in host-visible, coherent, persistently mapped memory.
//!
//! That is the right choice for lavapipe and for integrated GPUs (headsets), where all memory
//! is host memory. On a discrete GPU, kernels reading a large grid from host-visible memory go
//! over PCIe; there the grid wants a DEVICE_LOCAL buffer filled through a staging copy. We
//! prefer a memory type that is DEVICE_LOCAL *and* host-visible when the device has one
//! (resizable BAR) and fall back to plain host-visible memory otherwise.

use std::marker::PhantomData;
use std::sync::Arc;

use ash::vk;
use bytemuck::Pod;

use super::context::{GpuContext, Shared};
use super::error::{GpuError, GpuResult};

/// A storage buffer of `len` values of `T`, mapped for the host for its whole life.
///
/// Host access (`as_slice`, `as_mut_slice`, `write`) is only possible while no submission is
/// in flight, which the API guarantees: [`GpuContext::submit`] waits for completion, and the
/// buffer is `Send` but not `Sync`, so no other thread can read it during a submission.
pub struct GpuBuffer<T: Pod> {
    shared: Arc<Shared>,
    buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    ptr: *mut T,
    len: usize,
    _marker: PhantomData<T>,
}

// SAFETY: the mapping is owned by this buffer; moving it to another thread moves the only
// handle to it. Not Sync: see the type's doc.
unsafe impl<T: Pod + Send> Send for GpuBuffer<T> {}

impl<T: Pod> std::fmt::Debug for GpuBuffer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuBuffer")
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

/// A borrowed buffer handle to bind in a dispatch; the borrow keeps the buffer alive.
#[derive(Clone, Copy, Debug)]
pub struct BufferRef<'a> {
    buffer: vk::Buffer,
    _borrow: PhantomData<&'a ()>,
}

impl BufferRef<'_> {
    pub(crate) fn raw(&self) -> vk::Buffer {
        self.buffer
    }
}

fn find_memory_type(
    props: &vk::PhysicalDeviceMemoryProperties,
    type_bits: u32,
    wanted: vk::MemoryPropertyFlags,
) -> Option<u32> {
    (0..props.memory_type_count).find(|&i| {
        type_bits & (1 << i) != 0
            && props.memory_types[i as usize]
                .property_flags
                .contains(wanted)
    })
}

impl<T: Pod> GpuBuffer<T> {
    /// A zero-filled buffer of `len` elements.
    ///
    /// # Errors
    /// Too large for the device's storage-buffer range, no host-visible memory, or a Vulkan
    /// allocation failure.
    pub fn zeroed(ctx: &GpuContext, len: usize) -> GpuResult<Self> {
        let shared = ctx.shared().clone();
        let elem = std::mem::size_of::<T>() as u64;
        let bytes = (len as u64)
            .checked_mul(elem)
            .ok_or(GpuError::BufferTooLarge {
                bytes: u64::MAX,
                max: shared.max_storage_buffer_range,
            })?;
        if bytes > shared.max_storage_buffer_range {
            return Err(GpuError::BufferTooLarge {
                bytes,
                max: shared.max_storage_buffer_range,
            });
        }
        // Vulkan forbids empty buffers; keep at least 16 bytes, a multiple of 4.
        let alloc_bytes = bytes.max(16).div_ceil(4) * 4;
        let d = &shared.device;
        // SAFETY: valid create/allocate infos; every handle is destroyed on the error paths
        // below or in Drop.
        unsafe {
            let buffer = d.create_buffer(
                &vk::BufferCreateInfo::default()
                    .size(alloc_bytes)
                    .usage(
                        vk::BufferUsageFlags::STORAGE_BUFFER
                            | vk::BufferUsageFlags::TRANSFER_SRC
                            | vk::BufferUsageFlags::TRANSFER_DST,
                    )
                    .sharing_mode(vk::SharingMode::EXCLUSIVE),
                None,
            )?;
            let req = d.get_buffer_memory_requirements(buffer);
            let host =
                vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
            let choices = [
                find_memory_type(
                    &shared.memory,
                    req.memory_type_bits,
                    host | vk::MemoryPropertyFlags::DEVICE_LOCAL,
                ),
                find_memory_type(&shared.memory, req.memory_type_bits, host),
            ];
            let mut memory = None;
            let mut last_err = None;
            for index in choices.into_iter().flatten() {
                match d.allocate_memory(
                    &vk::MemoryAllocateInfo::default()
                        .allocation_size(req.size)
                        .memory_type_index(index),
                    None,
                ) {
                    Ok(m) => {
                        memory = Some(m);
                        break;
                    }
                    Err(e) => last_err = Some(e),
                }
            }
            let Some(memory) = memory else {
                d.destroy_buffer(buffer, None);
                return Err(match last_err {
                    Some(e) => GpuError::Vk(e),
                    None => GpuError::NoMemoryType { bytes: alloc_bytes },
                });
            };
            let mapped = d.bind_buffer_memory(buffer, memory, 0).and_then(|()| {
                d.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty())
            });
            let ptr = match mapped {
                Ok(p) => p.cast::<T>(),
                Err(e) => {
                    d.destroy_buffer(buffer, None);
                    d.free_memory(memory, None);
                    return Err(e.into());
                }
            };
            // minMemoryMapAlignment >= 64 covers every Pod type we use.
            debug_assert!(ptr.align_offset(std::mem::align_of::<T>()) == 0);
            std::ptr::write_bytes(ptr.cast::<u8>(), 0, alloc_bytes as usize);
            Ok(Self {
                shared,
                buffer,
                memory,
                ptr,
                len,
                _marker: PhantomData,
            })
        }
    }

    /// A buffer holding a copy of `data`.
    ///
    /// # Errors
    /// As [`GpuBuffer::zeroed`].
    pub fn from_slice(ctx: &GpuContext, data: &[T]) -> GpuResult<Self> {
        let mut b = Self::zeroed(ctx, data.len())?;
        b.as_mut_slice().copy_from_slice(data);
        Ok(b)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the buffer holds no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The contents, as last written by the host or by a completed submission.
    pub fn as_slice(&self) -> &[T] {
        // SAFETY: the mapping holds at least len elements, is aligned, stays mapped while self
        // lives, and no device access is in flight (see the type's doc).
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }

    /// Mutable contents; writes are visible to the next submission (coherent memory).
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        // SAFETY: as in as_slice, and &mut self makes this the only reference.
        unsafe { std::slice::from_raw_parts_mut(self.ptr, self.len) }
    }

    /// Copies `data` into the start of the buffer.
    ///
    /// # Errors
    /// [`GpuError::SizeMismatch`] when `data` is longer than the buffer.
    pub fn write(&mut self, data: &[T]) -> GpuResult<()> {
        if data.len() > self.len {
            return Err(GpuError::SizeMismatch {
                what: "data written to a GPU buffer",
                expected: self.len,
                got: data.len(),
            });
        }
        self.as_mut_slice()[..data.len()].copy_from_slice(data);
        Ok(())
    }

    /// A handle to bind this buffer in a dispatch.
    pub fn binding(&self) -> BufferRef<'_> {
        BufferRef {
            buffer: self.buffer,
            _borrow: PhantomData,
        }
    }
}

impl<T: Pod> Drop for GpuBuffer<T> {
    fn drop(&mut self) {
        // SAFETY: no submission using this buffer is in flight (submit waits).
        unsafe {
            self.shared.device.unmap_memory(self.memory);
            self.shared.device.destroy_buffer(self.buffer, None);
            self.shared.device.free_memory(self.memory, None);
        }
    }
}
