//! The last render and its features, reused for the frames after it while matching against
//! it keeps succeeding; rendered and described afresh when it is stale or gone.

use vanspr_render::{View, ViewPose};
use vanspr_stages::StageClock;
use vanspr_vision::{Features, NoUpdate};

use super::setup::Viewer;

/// With tracking, how often frames with nothing to track from (a starved stretch) render
/// afresh: every keyframe alone (5 frames) kept the seed-replica tower approach starved for 17
/// frames where a render every 3rd frame, as before keyframes were 5 apart, gave up after 7.
const STARVED_RENDER_EVERY: usize = 3;

/// A render and its features.
pub(super) struct CachedRender {
    pub view: View,
    pub features: Features,
    /// Its features from the up-sampled octave, once a starved frame has needed them.
    pub fine: Option<Features>,
    /// Frames matched against it since it was rendered.
    age: usize,
}

impl CachedRender {
    pub fn new(view: View, features: Features) -> Self {
        Self {
            view,
            features,
            fine: None,
            age: 0,
        }
    }
}

/// The render cache: the last render, reused for `render_every - 1` frames after it (at most
/// `STARVED_RENDER_EVERY - 1` with tracking, where only frames with nothing to track from
/// come to it).
pub(super) struct RenderCache {
    pub entry: Option<CachedRender>,
    every: usize,
}

impl RenderCache {
    pub fn new(render_every: usize, tracking: bool) -> Self {
        Self {
            entry: None,
            every: match tracking {
                true => render_every.min(STARVED_RENDER_EVERY),
                false => render_every,
            },
        }
    }

    /// Forget the render: the next frame renders afresh.
    pub fn clear(&mut self) {
        self.entry = None;
    }

    /// Reuse the last render while it is young, else render and describe the view at
    /// `pose`. Whether the render is fresh; an error where no render is had.
    pub fn render_or_reuse(
        &mut self,
        viewer: &mut Viewer,
        pose: &ViewPose,
        clock: &StageClock,
    ) -> Result<bool, String> {
        let stale = self.entry.as_ref().is_none_or(|c| c.age + 1 >= self.every);
        if !stale {
            if let Some(entry) = self.entry.as_mut() {
                entry.age += 1;
            }
            return Ok(false);
        }
        self.entry = None;
        let view = match clock.time("render", || viewer.renderer.render(&[*pose])) {
            Ok(mut views) => views.remove(0),
            Err(e) => return Err(format!("render failed: {e}")),
        };
        if !view.sees_textured_world() {
            return Err(NoUpdate::NothingRendered.to_string());
        }
        let features = clock
            .time("describe render", || viewer.matcher.render_features(&view))
            .map_err(|e| e.to_string())?;
        self.entry = Some(CachedRender::new(view, features));
        Ok(true)
    }
}
