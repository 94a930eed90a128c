//! The race report: one self-contained HTML page (`report.html`) with the paper's figures,
//! built from a run folder read by [`crate::race::read_run`]. Pure: a [`RunRecord`] in, a
//! `String` out; the CLI writes it.
//!
//! What the page holds, in order: the leaderboard; an animated replay (play, pause, scrub,
//! speed) from the telemetry, which in a race with lidar can show a chosen car's scans; per
//! car, the trajectory on the track coloured by speed with the obstacles (Fig. 4 of the
//! paper), the inputs `d` and `δ` over time against their bounds (Fig. 5), the histogram of
//! solve time per step with `Ts` marked (Fig. 6); the table of
//! average solve times (Table III); lap times (chart and table) and each best lap against the
//! limit lap ([`crate::limit`]); the gaps between the cars over
//! the race; the incidents, each with a small map of where it happened; the entries with their
//! tunings; notes on what was left out.
//!
//! Decisions:
//! - Self-contained: inline CSS, inline SVG figures, the replay's data as JSON in a
//!   `<script type="application/json">` and its player as plain inline JS (`assets/`). No CDN,
//!   no font, no server: it opens from `file://` offline.
//! - Figures are drawn by plotters' SVG backend (see `plot`); the replay is the one drawing made
//!   in the browser, since it moves.
//! - Every figure is a `<figure class="fig" data-kind=...>` (`trajectory`, `inputs`,
//!   `solve-histogram`, `laps`, `gaps`, `incident-map`, `replay`), which the browser test and
//!   anyone scripting the page can find.
//! - The replay thins the telemetry past [`MAX_FRAMES`] frames and says so on the page.
//!
//! - `page`: the page; `tables`: its tables; `plot`: what the figures share;
//!   `fig_track`: Fig. 4 and incident maps; `fig_series`: Fig. 5, laps, gaps; `fig_solve`:
//!   Fig. 6 and Table III; `replay`: the replay's data; `replay_scans`: the lidar scans it
//!   can show.
//! - `fig_scan`: [`scan_at`], one car's lidar scan at a chosen time as an SVG and a CSV of
//!   its own (`pitwall report RUN_DIR --scan CAR --at T`), not part of the page.

mod fig_scan;
mod fig_series;
mod fig_solve;
mod fig_track;
mod page;
mod plot;
mod replay;
mod replay_scans;
mod tables;

pub use fig_scan::{scan_at, ScanAt, ScanAtError};
pub use page::html;
pub use plot::escape;
pub use replay::MAX_FRAMES;
pub use tables::MAX_INCIDENT_MAPS;

#[cfg(doc)]
use crate::race::RunRecord;

/// The figure kinds of the page (`data-kind` of each `<figure>`), in page order.
pub const FIGURE_KINDS: [&str; 7] =
    ["replay", "trajectory", "inputs", "solve-histogram", "laps", "gaps", "incident-map"];
