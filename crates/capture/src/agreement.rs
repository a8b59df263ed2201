//! Stage five, agreement: the verified hypotheses ranked by inliers, the best one's rivals
//! told apart from its twins (the same place, split off by the attitude's or height's
//! error), and the best one, if distinct, accepted only when the previous attempt's agrees
//! with it (a wrong fix is worse than none); else it waits for the next attempt.

use nalgebra::{Matrix3, Vector3};
use vanspr_ukf::chi_square_quantile;

use crate::report::{Hypothesis, Verdict};
use crate::Fix;

/// The best hypothesis must have this many times the inliers of the next one that passed.
const DISTINCT_RATIO: f64 = 2.0;
/// Two verified hypotheses of one attempt are the same place when their difference is
/// inside this quantile of their summed covariance (3 dof).
const SAME_PLACE_QUANTILE: f64 = 0.999;
/// Two hypotheses of consecutive attempts agree when their difference is inside this
/// quantile of its covariance (3 dof), and are consecutive within this long.
const AGREEMENT_QUANTILE: f64 = 0.999;
const AGREEMENT_WINDOW_NS: i64 = 2_500_000_000;
/// The prediction's own drift between two attempts, m/s (a lost INS's velocity error).
const DRIFT_MPS: f64 = 3.0;

/// A verified hypothesis waiting for the next attempt's to agree.
#[derive(Clone, Debug)]
struct Pending {
    stamp_ns: i64,
    /// PnP eye minus predicted eye, metres.
    offset_m: Vector3<f64>,
    cov_m2: Matrix3<f64>,
}

/// What the agreement stage remembers between attempts.
#[derive(Clone, Debug, Default)]
pub(crate) struct Agreement {
    pending: Option<Pending>,
}

impl Agreement {
    /// Whether a hypothesis waits for the next attempt to agree.
    pub fn is_waiting(&self) -> bool {
        self.pending.is_some()
    }

    /// The attempt at `stamp_ns` (the eye predicted at `predicted_eye_m`) is over these
    /// hypotheses: each with its verdict, the best verified first; and the fix, if one was
    /// accepted.
    pub fn conclude(
        &mut self,
        stamp_ns: i64,
        predicted_eye_m: &Vector3<f64>,
        mut hypotheses: Vec<Hypothesis>,
    ) -> (Vec<(Hypothesis, Verdict)>, Option<Fix>) {
        hypotheses.sort_by_key(|h| std::cmp::Reverse(h.outcome.as_ref().map_or(0, |_| h.inliers)));
        let passed: Vec<usize> = (0..hypotheses.len())
            .filter(|&i| hypotheses[i].outcome.is_ok())
            .collect();
        let mut verdicts: Vec<Verdict> = hypotheses
            .iter()
            .map(|h| match &h.outcome {
                Ok(_) => Verdict::Verified,
                Err(why) => Verdict::Refused(why.clone()),
            })
            .collect();
        let mut fix = None;
        match passed.first() {
            Some(&best) => {
                let second = mark_twins(&hypotheses, &passed, &mut verdicts);
                let (verdict, accepted) =
                    self.decide(stamp_ns, predicted_eye_m, &hypotheses[best], second);
                verdicts[best] = verdict;
                fix = accepted;
            }
            None => self.pending = None,
        }
        (hypotheses.into_iter().zip(verdicts).collect(), fix)
    }

    /// The best hypothesis's verdict against the runner-up's `second` inliers and the
    /// previous attempt's; the fix where it agrees. It waits where it is distinct and does
    /// not agree.
    fn decide(
        &mut self,
        stamp_ns: i64,
        predicted_eye_m: &Vector3<f64>,
        best: &Hypothesis,
        second: usize,
    ) -> (Verdict, Option<Fix>) {
        let Ok(candidate) = &best.outcome else {
            return (Verdict::Verified, None);
        };
        if (best.inliers as f64) < DISTINCT_RATIO * second as f64 {
            self.pending = None;
            let inliers = best.inliers;
            return (Verdict::NotDistinct { inliers, second }, None);
        }
        let offset = candidate.eye_local_m - predicted_eye_m;
        let agreed = self
            .pending
            .as_ref()
            .filter(|p| stamp_ns - p.stamp_ns <= AGREEMENT_WINDOW_NS)
            .map(|p| {
                let dt = (stamp_ns - p.stamp_ns) as f64 * 1e-9;
                let s =
                    p.cov_m2 + candidate.cov_m2 + Matrix3::identity() * (DRIFT_MPS * dt).powi(2);
                let d = offset - p.offset_m;
                let d2 = s
                    .try_inverse()
                    .map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[(0, 0)]);
                (d.norm(), d2)
            });
        let gate = chi_square_quantile(AGREEMENT_QUANTILE, 3.0);
        let (verdict, fix) = match agreed {
            Some((metres, distance2)) if distance2 <= gate => (
                Verdict::Accepted {
                    metres,
                    distance2,
                    gate,
                },
                Some(candidate.clone()),
            ),
            Some((metres, distance2)) => (
                Verdict::Disagrees {
                    metres,
                    distance2,
                    gate,
                },
                None,
            ),
            None => (Verdict::Waiting, None),
        };
        self.pending = match fix {
            Some(_) => None,
            None => Some(Pending {
                stamp_ns,
                offset_m: offset,
                cov_m2: candidate.cov_m2,
            }),
        };
        (verdict, fix)
    }
}

/// Among the verified (`passed`, the best first), those whose pose is the best's (their
/// difference inside their summed covariance) are the same place, its votes split off by
/// the attitude's or height's error: no rivals. The most inliers of a rival.
fn mark_twins(hypotheses: &[Hypothesis], passed: &[usize], verdicts: &mut [Verdict]) -> usize {
    let best = passed[0];
    let Ok(candidate) = &hypotheses[best].outcome else {
        return 0;
    };
    let same_place = |i: usize| {
        hypotheses[i].outcome.as_ref().is_ok_and(|other| {
            let d = other.eye_local_m - candidate.eye_local_m;
            (other.cov_m2 + candidate.cov_m2)
                .try_inverse()
                .is_some_and(|inv| {
                    (d.transpose() * inv * d)[(0, 0)]
                        <= chi_square_quantile(SAME_PLACE_QUANTILE, 3.0)
                })
        })
    };
    let mut second = 0;
    for &i in passed.iter().skip(1) {
        if same_place(i) {
            verdicts[i] = Verdict::SamePlaceAs(best);
        } else {
            second = second.max(hypotheses[i].inliers);
        }
    }
    second
}
