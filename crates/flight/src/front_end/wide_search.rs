//! The wide search: after a coast, a render at the prior that cannot be matched although the
//! frame has features may be too far off for its view to overlap the frame (a long coast, a
//! poor handoff), so a coarse grid of renders around it is searched before giving up.

use vanspr_capture::Prediction;
use vanspr_render::{BodyPose, View, ViewPose};
use vanspr_vision::{Features, FrameMatches, NoUpdate};

use super::render_cache::CachedRender;
use super::setup::{poses_on_grid, Viewer};

/// The grid's spacing: this many sigmas of the prior's horizontal position, and at least
/// `WIDE_SEARCH_MIN_M` (a render a few metres off fails as the first did).
const WIDE_SEARCH_SIGMAS: f64 = 2.0;
const WIDE_SEARCH_MIN_M: f64 = 25.0;
/// The search runs only after this long without a matched frame (a coast), and at most
/// once in this long: a frame that is merely starved (a view past the imagery, a bland field)
/// is not helped by eight more renders, and each search costs about eight frames' work.
const WIDE_SEARCH_AFTER_NS: i64 = 3_000_000_000;
/// Each search that finds nothing doubles the wait before the next, up to this.
const WIDE_SEARCH_LONGEST_INTERVAL_NS: i64 = 12_000_000_000;

/// When the wide search may run next.
#[derive(Debug)]
pub(super) struct WideSearch {
    last_match_ns: Option<i64>,
    last_search_ns: Option<i64>,
    interval_ns: i64,
}

impl Default for WideSearch {
    fn default() -> Self {
        Self {
            last_match_ns: None,
            last_search_ns: None,
            interval_ns: WIDE_SEARCH_AFTER_NS,
        }
    }
}

impl WideSearch {
    /// Whether a search is due at `stamp_ns`: after a coast, and rested since the last.
    pub fn due(&self, stamp_ns: i64) -> bool {
        let coasting = self
            .last_match_ns
            .is_none_or(|t| stamp_ns - t >= WIDE_SEARCH_AFTER_NS);
        let rested = self
            .last_search_ns
            .is_none_or(|t| stamp_ns - t >= self.interval_ns);
        coasting && rested
    }

    /// A frame matched at `stamp_ns`: the coast is over.
    pub fn matched(&mut self, stamp_ns: i64) {
        self.last_match_ns = Some(stamp_ns);
    }

    /// The search after a failed fresh render (`first`, why it failed): the matches of the
    /// best of eight renders around the prior, with that render to cache and how the points
    /// were found, for `updates.csv`; or why none matched.
    pub fn search(
        &mut self,
        viewer: &mut Viewer,
        real: &Features,
        prediction: &Prediction,
        pose: &ViewPose,
        stamp_ns: i64,
        first: &NoUpdate,
    ) -> Result<(FrameMatches, CachedRender, String), NoUpdate> {
        self.last_search_ns = Some(stamp_ns);
        let spacing_ne_m = prediction
            .sigma_ne_m()
            .map(|sigma| (WIDE_SEARCH_SIGMAS * sigma).max(WIDE_SEARCH_MIN_M));
        match best_of_grid(viewer, real, &prediction.body, pose, spacing_ne_m) {
            Some((found, features, matches, cell)) => {
                self.interval_ns = WIDE_SEARCH_AFTER_NS;
                let note = format!(
                    "wide search: the render at {:+.0} m north, {:+.0} m east of the prior matched ({first})",
                    cell[0] as f64 * spacing_ne_m[0],
                    cell[1] as f64 * spacing_ne_m[1]
                );
                Ok((matches, CachedRender::new(found, features), note))
            }
            None => {
                self.interval_ns = (2 * self.interval_ns).min(WIDE_SEARCH_LONGEST_INTERVAL_NS);
                let first = match first {
                    NoUpdate::Starved(why) => why.clone(),
                    other => other.to_string(),
                };
                let why = format!(
                    "{first}; no render of the wide search ({:.0} m x {:.0} m grid) matched either",
                    spacing_ne_m[0], spacing_ne_m[1]
                );
                Err(NoUpdate::Starved(why))
            }
        }
    }
}

/// Render the eight cells of a grid around the prior pose (north/east steps of
/// `spacing_ne_m`, the prior's attitude and height) in one submission and match the frame
/// against each; the cell with the most inliers, if any matched.
pub(super) fn best_of_grid(
    viewer: &mut Viewer,
    real: &Features,
    body: &BodyPose,
    prior: &ViewPose,
    spacing_ne_m: [f64; 2],
) -> Option<(View, Features, FrameMatches, [i8; 2])> {
    let cells: Vec<[i8; 2]> = vanspr_updater::grid::GRID_CELLS[1..].to_vec();
    let poses = poses_on_grid(&viewer.local, body, &viewer.mount, &cells, spacing_ne_m);
    let views = viewer.renderer.render(&poses).ok()?;
    let (matcher, camera) = (&mut viewer.matcher, &viewer.camera);
    views
        .into_iter()
        .zip(cells)
        .filter(|(view, _)| view.sees_textured_world())
        .filter_map(|(view, cell)| {
            let features = matcher.render_features(&view).ok()?;
            let matches = matcher
                .match_features(real, camera, &features, &view, prior)
                .ok()?;
            Some((view, features, matches, cell))
        })
        .max_by_key(|(_, _, m, _)| m.inliers.len())
}
