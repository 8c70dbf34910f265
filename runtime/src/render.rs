//! CPU preview renderer: rasterises meshes into PNG images.
