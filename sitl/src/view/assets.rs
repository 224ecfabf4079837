//! The page and the libraries it loads, built into the binary: the view needs no file beside
//! it and nothing from the network. `sitl/web/vendor/refresh.sh` refreshes the libraries.

/// One file the server serves.
#[derive(Debug, Clone, Copy)]
pub struct Asset {
    /// Its URL path.
    pub path: &'static str,
    /// Its `Content-Type`.
    pub content_type: &'static str,
    /// Its bytes.
    pub body: &'static [u8],
}

const HTML: &str = "text/html; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";
const TEXT: &str = "text/plain; charset=utf-8";

/// An [`Asset`]: the file `$file` of the page's folder (sitl/web), served at `$path`.
macro_rules! asset {
    ($path:literal, $type:expr, $file:literal) => {
        Asset {
            path: $path,
            content_type: $type,
            body: include_bytes!(concat!("../../web/", $file)),
        }
    };
}

/// Everything the page loads.
pub const ASSETS: &[Asset] = &[
    asset!("/", HTML, "index.html"),
    asset!("/app.js", JS, "app.js"),
    asset!("/style.css", CSS, "style.css"),
    asset!("/vendor/three.module.js", JS, "vendor/three.module.js"),
    asset!("/vendor/three.core.js", JS, "vendor/three.core.js"),
    asset!("/vendor/uPlot.iife.min.js", JS, "vendor/uPlot.iife.min.js"),
    asset!("/vendor/uPlot.min.css", CSS, "vendor/uPlot.min.css"),
    asset!("/vendor/LICENSES.txt", TEXT, "vendor/LICENSES.txt"),
];
