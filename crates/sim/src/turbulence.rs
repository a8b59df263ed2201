//! Atmospheric turbulence: Dryden gusts (MIL-F-8785C 3.7, MIL-HDBK-1797 appendix A) and the
//! small motions an aircraft makes in them.
//!
//! Each gust component has the Dryden spectrum for an aircraft crossing a frozen field at its
//! true airspeed (ω = V Ω), with the intensities and scale lengths of the specification at the
//! run's height above the ground: below 1,000 ft from the wind at 20 ft (light 15 kt,
//! moderate 30 kt, severe 45 kt), above 2,000 ft from the probability-of-exceedance table
//! (1e-2, 1e-3, 1e-5), linearly between, as MATLAB's Aerospace Blockset and JSBSim do.
//!
//! The gusts are synthesized as sums of sinusoids (the spectral representation of Shinozuka
//! and Deodatis, 1991): 160 log-spaced frequencies from 0.005 to 40 rad/s, each at a random
//! frequency within its bin and a random phase, with amplitude sqrt(2 Φ(ω) Δω). The aircraft's
//! response to each gust is a small linear transfer function applied per frequency, so every
//! motion is a sum of sinusoids too: position, velocity, acceleration, attitude and body rate
//! are analytic and are each other's exact derivatives, which the IMU synthesis requires.
//!
//! The response is a linear sketch of a stable airframe with a pilot or autopilot holding
//! attitude, path and speed, not a six-degree-of-freedom model (time constants below):
//! - bank from the roll gust p_g through the roll mode (0.4 s), held at 0.5 rad/s;
//! - pitch and heading turned into the gust's angle of attack w_g / V (short period, 3 rad/s,
//!   ζ 0.7) and sideslip v_g / V (Dutch roll, 2 rad/s, ζ 0.3), each held at 0.3 rad/s;
//! - the flight path carried by the vertical gust (plunge lag 0.7 s, glide-path hold
//!   0.15 rad/s) and the lateral gust (1.5 s, track hold 0.1 rad/s), and the ground speed by
//!   the along-track gust (speed held through drag, 8 s; no along-track position hold).
//!
//! At 1,000 ft and 80 m/s, light turbulence gives 0.67 degrees RMS of bank, 0.61 deg/s of roll
//! rate, 0.39 degrees of pitch, 0.57 m/s of vertical speed and 0.42 m/s of ground speed (over
//! four hour-long draws; the test below bounds them).

use nalgebra::{Complex, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// The wing span the roll gust's spectrum is drawn for: a light aircraft's, 11 m.
pub const LIGHT_AIRCRAFT_SPAN_M: f64 = 11.0;

const FEET_M: f64 = 0.3048;
const KNOT_MPS: f64 = 1852.0 / 3600.0;

/// Turbulence severity, as the specification names its levels.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TurbulenceLevel {
    /// Calm air: the profile is flown exactly.
    None,
    /// Wind at 20 ft of 15 kt; probability of exceedance 1e-2 aloft. The default.
    #[default]
    Light,
    /// 30 kt; 1e-3.
    Moderate,
    /// 45 kt; 1e-5.
    Severe,
}

impl TurbulenceLevel {
    /// The name as scenario files write it.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Light => "light",
            Self::Moderate => "moderate",
            Self::Severe => "severe",
        }
    }

    fn wind_at_20_ft_mps(self) -> f64 {
        KNOT_MPS
            * match self {
                Self::None => 0.0,
                Self::Light => 15.0,
                Self::Moderate => 30.0,
                Self::Severe => 45.0,
            }
    }

    /// σ aloft (MIL-F-8785C figure 7, as JSBSim tabulates it), ft/s, at 500, 1,750, 3,750,
    /// 7,500 and 15,000 ft.
    fn sigma_aloft_ftps(self) -> [f64; 5] {
        match self {
            Self::None => [0.0; 5],
            Self::Light => [6.6, 6.9, 7.4, 6.7, 4.6],
            Self::Moderate => [8.6, 9.6, 10.6, 10.1, 8.0],
            Self::Severe => [15.6, 17.6, 23.0, 23.6, 22.1],
        }
    }
}

/// The Dryden parameters at one height: intensities (m/s) and scale lengths (m), in the
/// MIL-HDBK-1797 form where the lateral and vertical spectra use 2 L.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrydenParameters {
    /// σ of the along-track, lateral and vertical gusts.
    pub sigma_mps: [f64; 3],
    /// L_u, L_v, L_w.
    pub scale_m: [f64; 3],
}

impl DrydenParameters {
    /// The specification's values at `agl_m` above the ground.
    pub fn at(level: TurbulenceLevel, agl_m: f64) -> Self {
        let h_ft = (agl_m / FEET_M).max(10.0);
        let low = |h_ft: f64| {
            let sigma_w = 0.1 * level.wind_at_20_ft_mps();
            let k = 0.177 + 0.000_823 * h_ft;
            let sigma_uv = sigma_w / k.powf(0.4);
            let l_u = h_ft / k.powf(1.2) * FEET_M;
            Self {
                sigma_mps: [sigma_uv, sigma_uv, sigma_w],
                scale_m: [l_u, l_u / 2.0, h_ft * FEET_M / 2.0],
            }
        };
        let aloft = |h_ft: f64| {
            let heights = [500.0, 1750.0, 3750.0, 7500.0, 15000.0];
            let table = level.sigma_aloft_ftps();
            let sigma = interpolate(&heights, &table, h_ft) * FEET_M;
            let l = 1750.0 * FEET_M;
            Self {
                sigma_mps: [sigma; 3],
                scale_m: [l, l / 2.0, l / 2.0],
            }
        };
        if h_ft <= 1000.0 {
            low(h_ft)
        } else if h_ft >= 2000.0 {
            aloft(h_ft)
        } else {
            let (a, b, s) = (low(1000.0), aloft(2000.0), (h_ft - 1000.0) / 1000.0);
            let mix = |x: [f64; 3], y: [f64; 3]| std::array::from_fn(|i| x[i] + s * (y[i] - x[i]));
            Self {
                sigma_mps: mix(a.sigma_mps, b.sigma_mps),
                scale_m: mix(a.scale_m, b.scale_m),
            }
        }
    }

    /// One-sided spectral density of gust component `axis` (0 u, 1 v, 2 w) at ω, (m/s)² per
    /// rad/s, for a true airspeed `v_mps`.
    pub fn gust_psd(&self, axis: usize, omega: f64, v_mps: f64) -> f64 {
        let (sigma, l) = (self.sigma_mps[axis], self.scale_m[axis]);
        if axis == 0 {
            let x = l * omega / v_mps;
            sigma * sigma * 2.0 * l / (std::f64::consts::PI * v_mps) / (1.0 + x * x)
        } else {
            let x = 2.0 * l * omega / v_mps;
            sigma * sigma * 2.0 * l / (std::f64::consts::PI * v_mps) * (1.0 + 3.0 * x * x)
                / ((1.0 + x * x) * (1.0 + x * x))
        }
    }

    /// One-sided spectral density of the roll gust p_g (MIL-F-8785C), (rad/s)² per rad/s,
    /// for a wing span `span_m`.
    pub fn roll_gust_psd(&self, omega: f64, v_mps: f64, span_m: f64) -> f64 {
        let sigma_w = self.sigma_mps[2];
        let l_w = 2.0 * self.scale_m[2];
        let corner = 4.0 * span_m * omega / (std::f64::consts::PI * v_mps);
        sigma_w * sigma_w / (v_mps * l_w)
            * 0.8
            * (std::f64::consts::PI * l_w / (4.0 * span_m)).powf(1.0 / 3.0)
            / (1.0 + corner * corner)
    }
}

fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x <= xs[0] {
        return ys[0];
    }
    for k in 1..xs.len() {
        if x <= xs[k] {
            let s = (x - xs[k - 1]) / (xs[k] - xs[k - 1]);
            return ys[k - 1] + s * (ys[k] - ys[k - 1]);
        }
    }
    ys[ys.len() - 1]
}

/// One motion as a sum of sinusoids: value Σ a cos(ω t + φ).
#[derive(Clone, Debug, Default, PartialEq)]
struct Sinusoids {
    terms: Vec<(f64, f64, f64)>,
}

impl Sinusoids {
    /// Value, first and second derivative at `t_s`.
    fn at(&self, t_s: f64) -> [f64; 3] {
        let mut out = [0.0; 3];
        for &(amplitude, omega, phase) in &self.terms {
            let (s, c) = (omega * t_s + phase).sin_cos();
            out[0] += amplitude * c;
            out[1] -= amplitude * omega * s;
            out[2] -= amplitude * omega * omega * c;
        }
        out
    }
}

/// The aircraft's small motions in turbulence, relative to the profile it holds: displacement
/// along track, right of track and down, and bank, pitch and heading.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Turbulence {
    displacement: [Sinusoids; 3],
    attitude: [Sinusoids; 3],
}

/// The turbulence motions at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurbulenceState {
    /// Displacement along track, right of it and down, m; with its first and second
    /// derivatives.
    pub displacement_m: [Vector3<f64>; 3],
    /// Roll, pitch and yaw increments, rad; with their rates.
    pub attitude_rad: [Vector3<f64>; 2],
}

const FREQUENCIES: usize = 160;
const OMEGA_MIN: f64 = 0.005;
const OMEGA_MAX: f64 = 40.0;

fn first_order(s: Complex<f64>, tau: f64) -> Complex<f64> {
    Complex::new(1.0, 0.0) / (s * tau + 1.0)
}

fn second_order(s: Complex<f64>, omega: f64, zeta: f64) -> Complex<f64> {
    Complex::new(omega * omega, 0.0) / (s * s + s * (2.0 * zeta * omega) + omega * omega)
}

fn washout(s: Complex<f64>, omega: f64) -> Complex<f64> {
    s / (s + omega)
}

impl Turbulence {
    /// Turbulence of `level` for a flight at `agl_m` above the ground and `airspeed_mps`, by an
    /// aircraft of span `span_m`, drawn from `seed`.
    pub fn dryden(
        level: TurbulenceLevel,
        agl_m: f64,
        airspeed_mps: f64,
        span_m: f64,
        seed: u64,
    ) -> Self {
        if level == TurbulenceLevel::None || airspeed_mps < 1.0 {
            return Self::default();
        }
        let p = DrydenParameters::at(level, agl_m);
        let v = airspeed_mps;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7000_0000_0D47_DE11);
        let ratio = (OMEGA_MAX / OMEGA_MIN).powf(1.0 / FREQUENCIES as f64);
        // Each gust's frequencies and phases, drawn once: a motion driven by one gust shares
        // that gust's phases, as it would in the air.
        let mut draw_gust = |psd: &dyn Fn(f64) -> f64| -> Vec<(f64, f64, f64)> {
            (0..FREQUENCIES)
                .map(|k| {
                    let low = OMEGA_MIN * ratio.powi(k as i32);
                    let high = low * ratio;
                    let omega = low + (high - low) * crate::uniform(&mut rng);
                    let phase = std::f64::consts::TAU * crate::uniform(&mut rng);
                    ((2.0 * psd(omega) * (high - low)).sqrt(), omega, phase)
                })
                .collect()
        };
        let u = draw_gust(&|w| p.gust_psd(0, w, v));
        let side = draw_gust(&|w| p.gust_psd(1, w, v));
        let vertical = draw_gust(&|w| p.gust_psd(2, w, v));
        let roll = draw_gust(&|w| p.roll_gust_psd(w, v, span_m));
        let respond =
            |gust: &[(f64, f64, f64)], h: &dyn Fn(Complex<f64>) -> Complex<f64>| Sinusoids {
                terms: gust
                    .iter()
                    .map(|&(a, omega, phase)| {
                        let g = h(Complex::new(0.0, omega));
                        (a * g.norm(), omega, phase + g.arg())
                    })
                    .collect(),
            };
        // Velocity responses divided by s: displacements.
        let along = respond(&u, &|s| first_order(s, 8.0) / s);
        let right = respond(&side, &|s| first_order(s, 1.5) * washout(s, 0.1) / s);
        let down = respond(&vertical, &|s| first_order(s, 0.7) * washout(s, 0.15) / s);
        let bank = respond(&roll, &|s| first_order(s, 0.4) / (s + 0.5));
        // An up-gust (w_g < 0) raises the angle of attack; the nose weathercocks down into it.
        let pitch = respond(&vertical, &|s| {
            second_order(s, 3.0, 0.7) * washout(s, 0.3) * (1.0 / v)
        });
        // Air moving right comes from the left: the nose turns left into it.
        let heading = respond(&side, &|s| {
            second_order(s, 2.0, 0.3) * washout(s, 0.3) * (-1.0 / v)
        });
        Self {
            displacement: [along, right, down],
            attitude: [bank, pitch, heading],
        }
    }

    /// The motions at `t_s` after the start.
    pub fn at(&self, t_s: f64) -> TurbulenceState {
        let d = self.displacement.each_ref().map(|s| s.at(t_s));
        let a = self.attitude.each_ref().map(|s| s.at(t_s));
        TurbulenceState {
            displacement_m: std::array::from_fn(|k| Vector3::new(d[0][k], d[1][k], d[2][k])),
            attitude_rad: std::array::from_fn(|k| Vector3::new(a[0][k], a[1][k], a[2][k])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn integral(f: impl Fn(f64) -> f64) -> f64 {
        // Trapezoids on a log grid from 1e-6 to 1e4 rad/s.
        let n = 200_000;
        let (a, b) = (1e-6f64.ln(), 1e4f64.ln());
        (0..n)
            .map(|k| {
                let (x0, x1) = (
                    (a + (b - a) * k as f64 / n as f64).exp(),
                    (a + (b - a) * (k + 1) as f64 / n as f64).exp(),
                );
                0.5 * (f(x0) + f(x1)) * (x1 - x0)
            })
            .sum()
    }

    #[test]
    fn each_gust_spectrum_integrates_to_its_variance() {
        for (level, agl_m) in [
            (TurbulenceLevel::Light, 150.0),
            (TurbulenceLevel::Moderate, 450.0),
            (TurbulenceLevel::Light, 900.0),
        ] {
            let p = DrydenParameters::at(level, agl_m);
            for axis in 0..3 {
                let variance = integral(|w| p.gust_psd(axis, w, 80.0));
                let sigma = p.sigma_mps[axis];
                assert!(
                    (variance / (sigma * sigma) - 1.0).abs() < 2e-3,
                    "{level:?} {agl_m} axis {axis}: {variance} vs {}",
                    sigma * sigma
                );
            }
        }
    }

    #[test]
    fn intensities_follow_the_specification() {
        // Below 1,000 ft: σ_w = 0.1 W20; at 1,000 ft the horizontal intensity equals it and
        // L_u = 1,000 ft (the scaling's denominator is 1 there).
        let low = DrydenParameters::at(TurbulenceLevel::Light, 1000.0 * FEET_M);
        assert!((low.sigma_mps[2] - 1.5 * KNOT_MPS).abs() < 1e-12);
        assert!((low.sigma_mps[0] - low.sigma_mps[2]).abs() < 1e-12);
        assert!((low.scale_m[0] - 1000.0 * FEET_M).abs() < 1e-9);
        // At 100 ft the horizontal gusts are stronger than the vertical: 1 / 0.2593^0.4.
        let near = DrydenParameters::at(TurbulenceLevel::Light, 100.0 * FEET_M);
        assert!((near.sigma_mps[0] / near.sigma_mps[2] - 1.7163).abs() < 1e-3);
        // Aloft: the table, moderate at 3,750 ft is 10.6 ft/s.
        let aloft = DrydenParameters::at(TurbulenceLevel::Moderate, 3750.0 * FEET_M);
        assert!((aloft.sigma_mps[1] - 10.6 * FEET_M).abs() < 1e-12);
        // Between 1,000 and 2,000 ft, linear: the midpoint is the mean of the two ends.
        let mid = DrydenParameters::at(TurbulenceLevel::Light, 1500.0 * FEET_M);
        let aloft_2000 = DrydenParameters::at(TurbulenceLevel::Light, 2000.0 * FEET_M);
        assert!(
            (mid.sigma_mps[2] - 0.5 * (low.sigma_mps[2] + aloft_2000.sigma_mps[2])).abs() < 1e-12
        );
        let calm = Turbulence::dryden(TurbulenceLevel::None, 300.0, 80.0, 11.0, 1);
        assert_eq!(calm.at(12.0).attitude_rad[0], Vector3::zeros());
    }

    #[test]
    fn the_motions_are_their_own_derivatives() {
        let t = Turbulence::dryden(TurbulenceLevel::Moderate, 300.0, 80.0, 11.0, 7);
        let h = 1e-4;
        for time in [0.0, 3.3, 41.0] {
            let (a, b, c) = (t.at(time - h), t.at(time), t.at(time + h));
            let rate = (c.displacement_m[0] - a.displacement_m[0]) / (2.0 * h);
            let accel = (c.displacement_m[1] - a.displacement_m[1]) / (2.0 * h);
            assert!((rate - b.displacement_m[1]).norm() < 1e-6);
            assert!((accel - b.displacement_m[2]).norm() < 1e-4);
            let turn = (c.attitude_rad[0] - a.attitude_rad[0]) / (2.0 * h);
            assert!((turn - b.attitude_rad[1]).norm() < 1e-7);
        }
    }

    #[test]
    fn light_turbulence_moves_the_aircraft_by_realistic_amounts() {
        // RMS over an hour of time samples, over four draws.
        let mut sums = [0.0; 5];
        let mut count = 0.0;
        for seed in 0..4 {
            let t = Turbulence::dryden(TurbulenceLevel::Light, 1000.0 * FEET_M, 80.0, 11.0, seed);
            for k in 0..36_000 {
                let s = t.at(k as f64 * 0.1);
                sums[0] += s.attitude_rad[0].x.powi(2);
                sums[1] += s.attitude_rad[1].x.powi(2);
                sums[2] += s.displacement_m[1].z.powi(2);
                sums[3] += s.displacement_m[1].x.powi(2);
                sums[4] += s.attitude_rad[0].y.powi(2);
                count += 1.0;
            }
        }
        let rms = sums.map(|s| (s / count).sqrt());
        let (bank_deg, roll_rate_dps) = (rms[0].to_degrees(), rms[1].to_degrees());
        eprintln!(
            "light at 1,000 ft: bank {bank_deg:.2} deg, roll rate {roll_rate_dps:.2} deg/s, \
             vertical speed {:.2} m/s, ground speed {:.2} m/s, pitch {:.2} deg",
            rms[2],
            rms[3],
            rms[4].to_degrees()
        );
        assert!((0.2..1.5).contains(&bank_deg), "{bank_deg}");
        assert!((0.3..3.0).contains(&roll_rate_dps), "{roll_rate_dps}");
        assert!((0.1..1.0).contains(&rms[2]), "{}", rms[2]);
        assert!((0.1..1.5).contains(&rms[3]), "{}", rms[3]);
    }
}
