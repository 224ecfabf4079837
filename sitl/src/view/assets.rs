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

/// Everything the page loads.
pub const ASSETS: &[Asset] = &[
    Asset {
        path: "/",
        content_type: HTML,
        body: include_bytes!("../../web/index.html"),
    },
    Asset {
        path: "/app.js",
        content_type: JS,
        body: include_bytes!("../../web/app.js"),
    },
    Asset {
        path: "/style.css",
        content_type: CSS,
        body: include_bytes!("../../web/style.css"),
    },
    Asset {
        path: "/vendor/three.module.js",
        content_type: JS,
        body: include_bytes!("../../web/vendor/three.module.js"),
    },
    Asset {
        path: "/vendor/three.core.js",
        content_type: JS,
        body: include_bytes!("../../web/vendor/three.core.js"),
    },
    Asset {
        path: "/vendor/uPlot.iife.min.js",
        content_type: JS,
        body: include_bytes!("../../web/vendor/uPlot.iife.min.js"),
    },
    Asset {
        path: "/vendor/uPlot.min.css",
        content_type: CSS,
        body: include_bytes!("../../web/vendor/uPlot.min.css"),
    },
    Asset {
        path: "/vendor/LICENSES.txt",
        content_type: TEXT,
        body: include_bytes!("../../web/vendor/LICENSES.txt"),
    },
];
