//! The body preview (today's main job) writes PNGs that decode and a glTF that loads.

#[test]
fn body_preview_writes_decodable_pngs_and_a_loadable_animated_glb() {
    let dir = std::env::temp_dir().join(format!("dip-preview-{}", std::process::id()));
    let out = dip_runtime::preview::body_preview(&dir).expect("preview");
    assert_eq!(out.pngs.len(), 2);
    for p in &out.pngs {
        let img = dip_runtime::render::Image::load_png(p).expect("png decodes");
        // Some pixels differ from the background: the body is in the picture.
        assert!(
            img.count_not([235, 235, 240]) > 10_000,
            "{} looks empty",
            p.display()
        );
    }
    let bytes = std::fs::read(&out.glb).expect("glb written");
    let doc = gltf::Gltf::from_slice(&bytes).expect("glb loads with the gltf crate");
    assert_eq!(doc.skins().count(), 1);
    assert_eq!(doc.skins().next().map(|s| s.joints().count()), Some(22));
    let anim = doc.animations().next().expect("one animation");
    // 2 keys x 40 frames.
    let sampler = anim.samplers().next().expect("a sampler");
    assert_eq!(sampler.input().count(), 80);
    assert!(doc.blob.as_ref().is_some_and(|b| b.len() > 100_000));
    let _ = std::fs::remove_dir_all(&dir);
}
