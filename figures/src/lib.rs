//! PNG figures of a run, like the paper's Figs. 1–8.
//!
//! [`write_figures`] renders five 1200×800 images from a trace:
//!
//! | file | contents | paper |
//! |------|----------|-------|
//! | `path.png` | robot path (X, Y) against the reference path, equal axis scaling | Fig. 1/5 |
//! | `pitch_yaw.png` | θ(t); δ(t) with δ_ref(t) | Fig. 2/6 |
//! | `pose_errors.png` | xₑ, yₑ, δₑ over time | Fig. 3/7 |
//! | `disturbance_errors.png` | dᵢ − d̂ᵢ, i = 1..3, over time | Fig. 4/8 |
//! | `torques.png` | τ_right, τ_left; Cθ, Cδ over time | — |
//!
//! [`write_health_figures`] renders the robot's health from its health samples, each figure
//! shading the spans at `Warn`, `Limp` and `Stop` of the level that governs it:
//!
//! | file | contents | shaded by |
//! |------|----------|-----------|
//! | `health_battery.png` | battery voltage, current, state of charge over time | battery level |
//! | `health_thermal.png` | per wheel FET and motor temperature; each wheel's derating | thermal level |
//! | `health_torque.png` | per wheel torque command against the drive's estimate | overall level |
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`, license in
//! `assets/DejaVuSans-LICENSE.txt`), so rendering needs no system fonts, fontconfig or
//! freetype.
//!
//! The controller study's figures are [`write_bar_chart`] and [`write_overlay`].

use std::path::PathBuf;

/// The row the health figures plot.
pub use records::HealthRow;
/// The trace row every figure of a run plots, named here once for the whole crate.
pub use records::TraceRow;

mod draw;
mod health;
mod run;
mod study;
#[cfg(test)]
mod tests;

pub use health::{write_health_figures, HEALTH_FIGURES};
pub use run::write_figures;
pub use study::{write_bar_chart, write_overlay, Bar, BarSeries, OverlayPanel};

/// Width of every figure, pixels.
pub const WIDTH: u32 = 1200;
/// Height of every figure, pixels.
pub const HEIGHT: u32 = 800;
/// Most points drawn per series; longer series are decimated to this.
pub const MAX_POINTS: usize = 4000;

/// Why figures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    /// The trace has no rows.
    #[error("no trace rows to plot")]
    Empty,
    /// The embedded font was rejected by the font backend.
    #[error("the embedded font could not be loaded")]
    Font,
    /// Drawing into the in-memory bitmap failed.
    #[error("drawing {file}: {message}")]
    Draw {
        /// File name of the figure being drawn.
        file: &'static str,
        /// The drawing backend's description of the failure.
        message: String,
    },
    /// PNG encoding failed.
    #[error("encoding {file}: {message}")]
    Encode {
        /// File name of the figure being encoded.
        file: &'static str,
        /// The encoder's description of the failure.
        message: String,
    },
    /// Writing the file failed (missing or unwritable directory, full disk, …).
    #[error("writing {path}: {source}")]
    Io {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A rendering thread panicked.
    #[error("rendering {file} panicked")]
    Panicked {
        /// File name of the figure being rendered.
        file: &'static str,
    },
}
