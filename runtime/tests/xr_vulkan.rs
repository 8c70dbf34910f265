//! An OpenXR session with a Vulkan graphics binding (XR_KHR_vulkan_enable2) against Monado
//! with the null compositor, the Vulkan device being lavapipe: instance and device created
//! through the runtime, the session reaches READY, begins, runs frames with no layers (the
//! compositor then reports SYNCHRONIZED / VISIBLE / FOCUSED) and ends.
//!
//! Needs Monado as `tests/xr_headless.rs` does (`XR_RUNTIME_JSON`, or the default install of
//! `scripts/build_monado.sh`) and a Vulkan ICD (lavapipe from `scripts/setup.sh`). Without
//! them it FAILS, unless `DIP_XR_OPTIONAL=1`, which makes it skip (print a line and pass).
//! Measured here: IDLE, READY, SYNCHRONIZED, VISIBLE, FOCUSED, ..., STOPPING, IDLE, EXITING
//! with 60 frames on llvmpipe in ~3 s.

use std::ffi::{CStr, c_char};
use std::time::{Duration, Instant};

use ash::vk;
use ash::vk::Handle;
use dip_runtime::xr::{RUNTIME_JSON_ENV, default_monado_manifest, runtime_json_from_env};
use openxr as xr;

fn skip(why: &str) {
    if std::env::var("DIP_XR_OPTIONAL").as_deref() == Ok("1") {
        eprintln!("xr_vulkan: skipped (DIP_XR_OPTIONAL=1): {why}");
        return;
    }
    panic!("{why}; set DIP_XR_OPTIONAL=1 to skip the OpenXR tests");
}

#[test]
fn vulkan_session_on_lavapipe_reaches_ready_runs_frames_and_ends() {
    let mut vars = vec![
        ("XRT_COMPOSITOR_NULL", "1".into()),
        ("SIMULATED_ENABLE", "1".into()),
        ("XRT_LOG", "error".into()),
        ("PROBER_LOG", "error".into()),
        ("XRT_COMPOSITOR_LOG", "error".into()),
        ("OXR_NO_PRINTING", "1".into()),
    ];
    if let Some(d) = default_monado_manifest().filter(|d| d.is_file()) {
        vars.push((RUNTIME_JSON_ENV, d.into_os_string()));
    }
    for (k, v) in vars {
        if std::env::var_os(k).is_none() {
            // SAFETY: the only test of this binary, before any OpenXR or Vulkan call.
            unsafe { std::env::set_var(k, v) };
        }
    }
    if let Err(e) = runtime_json_from_env() {
        return skip(&e.to_string());
    }
    // SAFETY: the system OpenXR loader conforms to the specification.
    let entry = match unsafe { xr::Entry::load(&()) } {
        Ok(e) => e,
        Err(e) => return skip(&format!("no OpenXR loader: {e}")),
    };
    let exts = entry.enumerate_extensions().expect("extensions");
    if !exts.khr_vulkan_enable2 {
        return skip("the runtime does not offer XR_KHR_vulkan_enable2");
    }
    let mut enabled = xr::ExtensionSet::default();
    enabled.khr_vulkan_enable2 = true;
    let instance = entry
        .create_instance(
            &xr::ApplicationInfo {
                application_name: "dip-xr-vulkan-test",
                application_version: 1,
                engine_name: "dip",
                engine_version: 1,
                api_version: xr::Version::new(1, 0, 0),
            },
            &enabled,
            &[],
            &(),
        )
        .expect("instance with XR_KHR_vulkan_enable2");
    let system = instance
        .system(xr::FormFactor::HEAD_MOUNTED_DISPLAY)
        .expect("HMD system");
    let reqs = instance
        .graphics_requirements::<xr::Vulkan>(system)
        .expect("Vulkan requirements");
    eprintln!(
        "runtime wants Vulkan {}..{}",
        reqs.min_api_version_supported, reqs.max_api_version_supported
    );
    // SAFETY: loads the system Vulkan loader (libvulkan.so.1).
    let vk_entry = match unsafe { ash::Entry::load() } {
        Ok(e) => e,
        Err(e) => return skip(&format!("no Vulkan loader: {e}")),
    };
    let gipa = vk_entry.static_fn().get_instance_proc_addr;
    let app = vk::ApplicationInfo::default()
        .application_name(c"dip-xr-vulkan-test")
        .api_version(vk::make_api_version(0, 1, 1, 0));
    let ici = vk::InstanceCreateInfo::default().application_info(&app);
    // SAFETY: `gipa` is the loader's vkGetInstanceProcAddr; the create info outlives the call.
    let vk_instance = unsafe {
        instance.create_vulkan_instance(
            system,
            std::mem::transmute::<
                vk::PFN_vkGetInstanceProcAddr,
                unsafe extern "system" fn(
                    *const std::ffi::c_void,
                    *const c_char,
                ) -> Option<unsafe extern "system" fn()>,
            >(gipa),
            &ici as *const _ as *const _,
        )
    }
    .expect("xrCreateVulkanInstanceKHR")
    .map_err(vk::Result::from_raw)
    .expect("vkCreateInstance through the runtime");
    let vk_instance_h = vk::Instance::from_raw(vk_instance as u64);
    // SAFETY: a valid instance made above by the same loader.
    let vk_inst = unsafe { ash::Instance::load(vk_entry.static_fn(), vk_instance_h) };
    // SAFETY: valid instance handle.
    let phys = unsafe { instance.vulkan_graphics_device(system, vk_instance) }
        .expect("xrGetVulkanGraphicsDevice2KHR");
    let phys_h = vk::PhysicalDevice::from_raw(phys as u64);
    // SAFETY: `phys_h` comes from the runtime for this instance.
    let props = unsafe { vk_inst.get_physical_device_properties(phys_h) };
    // SAFETY: device_name is NUL-terminated by the driver.
    let name = unsafe { CStr::from_ptr(props.device_name.as_ptr()) }.to_string_lossy();
    eprintln!("runtime chose Vulkan device {name}");
    // SAFETY: as above.
    let families = unsafe { vk_inst.get_physical_device_queue_family_properties(phys_h) };
    let qf = families
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::GRAPHICS))
        .expect("a graphics queue family") as u32;
    let prio = [1.0f32];
    let qci = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(qf)
        .queue_priorities(&prio)];
    let dci = vk::DeviceCreateInfo::default().queue_create_infos(&qci);
    // SAFETY: as for the instance.
    let device = unsafe {
        instance.create_vulkan_device(
            system,
            std::mem::transmute::<
                vk::PFN_vkGetInstanceProcAddr,
                unsafe extern "system" fn(
                    *const std::ffi::c_void,
                    *const c_char,
                ) -> Option<unsafe extern "system" fn()>,
            >(gipa),
            phys,
            &dci as *const _ as *const _,
        )
    }
    .expect("xrCreateVulkanDeviceKHR")
    .map_err(vk::Result::from_raw)
    .expect("vkCreateDevice through the runtime");
    // SAFETY: instance, device and queue indices made above for this system.
    let (session, mut waiter, mut stream) = unsafe {
        instance.create_session::<xr::Vulkan>(
            system,
            &xr::vulkan::SessionCreateInfo {
                instance: vk_instance,
                physical_device: phys,
                device,
                queue_family_index: qf,
                queue_index: 0,
            },
        )
    }
    .expect("xrCreateSession with a Vulkan binding");
    let mut buf = xr::EventDataBuffer::new();
    let mut states = Vec::new();
    let mut running = false;
    let mut frames = 0usize;
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut ended = false;
    while Instant::now() < deadline && !ended {
        while let Some(ev) = instance.poll_event(&mut buf).expect("poll") {
            if let xr::Event::SessionStateChanged(e) = ev {
                let s = e.state();
                states.push(s);
                match s {
                    xr::SessionState::READY => {
                        session
                            .begin(xr::ViewConfigurationType::PRIMARY_STEREO)
                            .expect("xrBeginSession");
                        running = true;
                    }
                    xr::SessionState::STOPPING => {
                        session.end().expect("xrEndSession");
                        running = false;
                        ended = true;
                    }
                    _ => {}
                }
            }
        }
        if running {
            let st = waiter.wait().expect("xrWaitFrame");
            stream.begin().expect("xrBeginFrame");
            stream
                .end(
                    st.predicted_display_time,
                    xr::EnvironmentBlendMode::OPAQUE,
                    &[],
                )
                .expect("xrEndFrame");
            frames += 1;
            if frames == 60 {
                session.request_exit().expect("xrRequestExitSession");
            }
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    eprintln!("states {states:?}, {frames} frames");
    assert!(states.contains(&xr::SessionState::READY), "{states:?}");
    assert!(frames >= 60, "{frames} frames in 20 s");
    assert!(
        states.contains(&xr::SessionState::FOCUSED) || states.contains(&xr::SessionState::VISIBLE),
        "{states:?}"
    );
    assert!(
        ended,
        "the session did not stop after xrRequestExitSession: {states:?}"
    );
    drop((session, waiter, stream));
}
