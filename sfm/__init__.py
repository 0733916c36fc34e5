"""360° structure from motion on equirectangular video (headless; never imports Qt or app)."""
