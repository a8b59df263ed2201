//! What an attempt found and decided, typed: each stage returns these, and they are rendered
//! to text once, where `updates.csv` and the logs need it.

use std::fmt;

use nalgebra::Vector3;

use crate::{Fix, MIN_INLIERS};

/// Why an attempt made no hypothesis at all.
#[derive(Clone, Debug, PartialEq)]
pub enum Unsearched {
    /// The prediction's view does not reach the ground.
    ViewMissesGround,
    /// The search region holds too few index features.
    NoImagery {
        /// The region's extent north-south and east-west, metres.
        extent_m: [f64; 2],
        /// The index's features in it.
        features: usize,
        /// The rectified view's texel, metres.
        texel_m: f64,
    },
    /// The index's descriptors do not load.
    DescriptorsUnreadable,
    /// A chunk of the index under the region could not be read from the package (the error
    /// names the file and what is wrong).
    IndexUnreadable(String),
    /// SIFT failed on the rectified frame.
    SiftFailed,
    /// Matching against the index failed.
    MatchingFailed(String),
}

impl fmt::Display for Unsearched {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("global capture: ")?;
        match self {
            Self::ViewMissesGround => f.write_str("the view does not reach the ground"),
            Self::NoImagery {
                extent_m,
                features,
                texel_m,
            } => write!(
                f,
                "no imagery under the search region ({:.0} m x {:.0} m around the prior; the index has {features} features there at {texel_m:.1} m)",
                extent_m[0], extent_m[1]
            ),
            Self::DescriptorsUnreadable => f.write_str("the index's descriptors do not load"),
            Self::IndexUnreadable(why) => write!(f, "the map index under the region: {why}"),
            Self::SiftFailed => f.write_str("SIFT failed on the rectified frame"),
            Self::MatchingFailed(why) => write!(f, "matching failed: {why}"),
        }
    }
}

/// What made a hypothesis.
#[derive(Clone, Debug, PartialEq)]
pub enum Evidence {
    /// A cluster of the index's votes.
    Votes {
        /// Its votes.
        count: usize,
    },
    /// A peak of the view's correlation with an imagery layer.
    Correlation {
        /// The peak's correlation.
        score: f64,
        /// The layer.
        layer: usize,
        /// The texel of the level it was found at, metres.
        texel_m: f64,
        /// The view's scale at the peak.
        scale: f64,
        /// The patches found again at the fine level, where the peak got that far.
        patches: Option<Patches>,
    },
}

/// A correlation peak's patches at the fine level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Patches {
    /// Found again.
    pub found: usize,
    /// Looked for.
    pub looked_for: usize,
    /// The fine level's texel, metres.
    pub fine_texel_m: f64,
    /// Of those found, on one affine map.
    pub agreeing: usize,
}

impl fmt::Display for Evidence {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Self::Votes { count } => write!(f, "{count} votes"),
            Self::Correlation {
                score,
                layer,
                texel_m,
                scale,
                patches,
            } => {
                write!(
                    f,
                    "correlation {score:.2} with layer {layer} at {texel_m:.0} m (scale {scale:.2})"
                )?;
                match patches {
                    Some(p) => write!(
                        f,
                        ", {} of {} patches found at {:.0} m, {} of them on one affine map",
                        p.found, p.looked_for, p.fine_texel_m, p.agreeing
                    ),
                    None => Ok(()),
                }
            }
        }
    }
}

/// Why a hypothesis's verification refused it.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// RANSAC PnP found no pose.
    NoPose,
    /// PnP kept fewer inliers than a fix needs.
    FewInliers(usize),
    /// PnP refined from the prior did not converge.
    NotConverged,
    /// Its attitude contradicts the filter's.
    Attitude {
        /// Its turn from the filter's attitude, degrees.
        turn_deg: f64,
        /// What 3 sigma and the mount allow, degrees.
        bound_deg: f64,
    },
    /// Its pose is not determined by its points.
    Undetermined,
    /// Its height contradicts the filter's.
    Height {
        /// Its height above the filter's, metres.
        above_m: f64,
        /// 3 sigma of the difference, metres.
        bound_m: f64,
    },
    /// It lies outside the prior's region.
    OutsidePrior {
        /// Its squared Mahalanobis distance from the prior.
        distance2: f64,
        /// The gate.
        gate: f64,
    },
    /// The view's centre is not in the frame.
    CentreOffFrame,
    /// The view does not resample to the fine level.
    NoResample,
    /// Too few patches see the terrain.
    FewPatches(usize),
    /// Its place is off the layer.
    OffLayer,
    /// Too few patches lie on one affine map.
    FewAgreeing(usize),
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Self::NoPose => f.write_str("PnP found no pose"),
            Self::FewInliers(n) => write!(f, "{n} PnP inliers, fewer than {MIN_INLIERS}"),
            Self::NotConverged => f.write_str("PnP from the prior did not converge"),
            Self::Attitude {
                turn_deg,
                bound_deg,
            } => write!(
                f,
                "its attitude is {turn_deg:.2} deg from the filter's (3 sigma and the mount allow {bound_deg:.2})"
            ),
            Self::Undetermined => f.write_str("its pose is not determined by its points"),
            Self::Height { above_m, bound_m } => write!(
                f,
                "its height is {above_m:+.0} m from the filter's (3 sigma is {bound_m:.0} m)"
            ),
            Self::OutsidePrior { distance2, gate } => write!(
                f,
                "it is outside the prior's region (squared distance {distance2:.1} > {gate:.1})"
            ),
            Self::CentreOffFrame => f.write_str("the view's centre is not in the frame"),
            Self::NoResample => f.write_str("the view does not resample"),
            Self::FewPatches(n) => {
                write!(f, "{n} patches see the terrain, fewer than {MIN_INLIERS}")
            }
            Self::OffLayer => f.write_str("its place is off the layer"),
            Self::FewAgreeing(n) => write!(f, "{n} patches agree, fewer than {MIN_INLIERS}"),
        }
    }
}

/// A hypothesis as its stage left it: what made it, where it puts the aircraft, its PnP
/// inliers, and its fix or why it was refused.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypothesis {
    /// What made it.
    pub evidence: Evidence,
    /// The position error it implies, north and east, metres.
    pub offset_ne_m: [f64; 2],
    /// Its fix, or why verification refused it.
    pub outcome: Result<Fix, Refusal>,
    /// Its PnP inliers.
    pub inliers: usize,
}

/// The agreement stage's word on one verified or refused hypothesis.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Verification refused it.
    Refused(Refusal),
    /// Verified, and neither the best nor its twin.
    Verified,
    /// Verified at the best's place (numbered from 0).
    SamePlaceAs(usize),
    /// The best, refused: another verified place has nearly as many inliers.
    NotDistinct {
        /// Its inliers.
        inliers: usize,
        /// The next place's.
        second: usize,
    },
    /// The best, accepted: the previous attempt's agrees.
    Accepted {
        /// Their distance, metres.
        metres: f64,
        /// Its squared Mahalanobis distance.
        distance2: f64,
        /// The gate.
        gate: f64,
    },
    /// The best, waiting: the previous attempt's is elsewhere.
    Disagrees {
        /// Their distance, metres.
        metres: f64,
        /// Its squared Mahalanobis distance.
        distance2: f64,
        /// The gate.
        gate: f64,
    },
    /// The best, waiting: the next attempt must agree.
    Waiting,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Self::Refused(why) => write!(f, "refused: {why}"),
            Self::Verified => Ok(()),
            Self::SamePlaceAs(best) => write!(f, "the same place as h{}", best + 1),
            Self::NotDistinct { inliers, second } => {
                write!(f, "refused: not distinct ({inliers} inliers against {second})")
            }
            Self::Accepted {
                metres,
                distance2,
                gate,
            } => write!(
                f,
                "accepted: agrees with the previous frame's within {metres:.1} m (squared distance {distance2:.1} <= {gate:.1})"
            ),
            Self::Disagrees {
                metres,
                distance2,
                gate,
            } => write!(
                f,
                "waiting: {metres:.0} m from the previous frame's (squared distance {distance2:.1} > {gate:.1})"
            ),
            Self::Waiting => f.write_str("waiting: the next frame must agree"),
        }
    }
}

/// An attempt that searched: the rectified view, the index's matches, and every hypothesis
/// with its verdict, the best verified first.
#[derive(Clone, Debug, PartialEq)]
pub struct Searched {
    /// The rectified view's texel, metres, and its size, texels.
    pub texel_m: f64,
    /// Its size, texels.
    pub size: [usize; 2],
    /// How far below the eye it was rectified onto, metres.
    pub plane_below_m: f64,
    /// Putative matches against the index.
    pub matches: usize,
    /// The predicted eye, local NED metres (a fix is reported as its offset from it).
    pub predicted_eye_m: Vector3<f64>,
    /// The hypotheses and their verdicts.
    pub hypotheses: Vec<(Hypothesis, Verdict)>,
}

impl fmt::Display for Searched {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "global capture at {:.1} m texels ({}x{}, the plane {:.0} m below), {} index matches: ",
            self.texel_m, self.size[0], self.size[1], self.plane_below_m, self.matches
        )?;
        if self.hypotheses.is_empty() {
            return f.write_str("no hypothesis");
        }
        for (k, (h, verdict)) in self.hypotheses.iter().enumerate() {
            if k > 0 {
                f.write_str(" | ")?;
            }
            write!(
                f,
                "h{} {} at {:+.0} N {:+.0} E, {} inliers",
                k + 1,
                h.evidence,
                h.offset_ne_m[0],
                h.offset_ne_m[1],
                h.inliers
            )?;
            if let Ok(fix) = &h.outcome {
                let d = fix.eye_local_m - self.predicted_eye_m;
                write!(
                    f,
                    " PnP {:+.0} N {:+.0} E {:+.0} D, sigma {:.1} m",
                    d.x,
                    d.y,
                    d.z,
                    fix.cov_m2.trace().sqrt()
                )?;
            }
            write!(f, ": {verdict}")?;
        }
        Ok(())
    }
}

/// An attempt's report: why it did not search, or what its search found.
#[derive(Clone, Debug, PartialEq)]
pub enum Report {
    /// It made no hypothesis.
    Unsearched(Unsearched),
    /// It searched.
    Searched(Searched),
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Self::Unsearched(why) => why.fmt(f),
            Self::Searched(searched) => searched.fmt(f),
        }
    }
}

/// Whether an `updates.csv` reason is a global capture's: its attempts' reports all begin so.
pub fn is_capture_reason(reason: &str) -> bool {
    reason.starts_with("global capture")
}
