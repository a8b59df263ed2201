//! The updater on problems with closed-form answers.

use std::ops::AddAssign;

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_inertial::RigidTransform;
use vanspr_inertial::{ImuCorrections, ImuErrorModel, NavState};

use crate::*;

fn filter_with_one_consider_state(p_north: f64, p_consider: f64) -> Ukf {
    let layout = StateLayout {
        consider: vec!["map_n [m]".into()],
        ..StateLayout::core()
    };
    let mean = FilterState {
        nav: NavState {
            t_ns: 0,
            pos: Geodetic::from_degrees(10.0, 20.0, 100.0),
            v_ned_mps: Vector3::zeros(),
            q_b_to_n: UnitQuaternion::identity(),
        },
        imu: ImuCorrections::default(),
        extra: DVector::from_vec(vec![0.0]),
    };
    let mut cov = DMatrix::identity(16, 16) * 1e-4;
    cov[(0, 0)] = p_north;
    cov[(15, 15)] = p_consider;
    Ukf::new(
        mean,
        cov,
        UkfOptions {
            weights: SigmaWeights::default(),
            layout,
        },
        ImuErrorModel::hg1700(),
        RigidTransform::identity(),
    )
    .expect("filter")
}

// z = north position + map offset + v: the Schmidt update must leave the consider state and
// its variance alone, and give north the variance of an update that knows the map offset is
// uncertain: P (P_c + R) / (P + P_c + R).
#[test]
fn a_consider_state_inflates_the_update_but_is_never_corrected() {
    let (p, pc, r) = (100.0, 25.0, 16.0);
    let mut ukf = filter_with_one_consider_state(p, pc);
    let frame = LocalTangentFrame::new(ukf.mean().nav.pos);
    let h = |x: &FilterState| {
        Some(DVector::from_vec(vec![
            frame.ned_of(&x.nav.pos).x + x.extra[0],
        ]))
    };
    let outcome = ukf.update(&Measurement {
        z: DVector::from_vec(vec![12.0]),
        r: DMatrix::from_element(1, 1, r),
        h: &h,
        nis_gate: None,
    });
    assert!(outcome.accepted);
    assert!(
        (outcome.nis - 144.0 / (p + pc + r)).abs() < 1e-9,
        "{}",
        outcome.nis
    );
    let cov = ukf.covariance();
    assert!(
        (cov[(0, 0)] - p * (pc + r) / (p + pc + r)).abs() < 1e-6,
        "{}",
        cov[(0, 0)]
    );
    assert!(
        (cov[(15, 15)] - pc).abs() < 1e-9,
        "consider variance changed: {}",
        cov[(15, 15)]
    );
    assert!(
        (cov[(0, 15)] + p / (p + pc + r) * pc).abs() < 1e-6,
        "cross-covariance {}",
        cov[(0, 15)]
    );
    assert_eq!(ukf.mean().extra[0], 0.0);
    let north = LocalTangentFrame::new(Geodetic::from_degrees(10.0, 20.0, 100.0))
        .ned_of(&ukf.mean().nav.pos)
        .x;
    assert!((north - 12.0 * p / (p + pc + r)).abs() < 1e-6, "{north}");
}

#[test]
fn the_nis_gate_rejects_without_touching_the_state() {
    let mut ukf = filter_with_one_consider_state(1.0, 1.0);
    let before = ukf.covariance().clone();
    let frame = LocalTangentFrame::new(ukf.mean().nav.pos);
    let h = |x: &FilterState| Some(DVector::from_vec(vec![frame.ned_of(&x.nav.pos).x]));
    let outcome = ukf.update(&Measurement {
        z: DVector::from_vec(vec![100.0]),
        r: DMatrix::from_element(1, 1, 1.0),
        h: &h,
        nis_gate: Some(chi_square_quantile(0.99, 1.0)),
    });
    assert!(!outcome.accepted);
    assert!(outcome
        .rejection
        .expect("reason")
        .contains("above the gate"));
    assert_eq!(ukf.covariance(), &before);
    let undefined = |_: &FilterState| None;
    let outcome = ukf.update(&Measurement {
        z: DVector::from_vec(vec![0.0]),
        r: DMatrix::from_element(1, 1, 1.0),
        h: &undefined,
        nis_gate: None,
    });
    assert!(!outcome.accepted);
}

// The Woodbury path against the dense one on the same problem: 12 two-dimensional
// measurements of position and attitude, correlated 2x2 blocks and a shared rank-1 term.
#[test]
fn the_structured_update_equals_the_dense_update() {
    let mut dense = filter_with_one_consider_state(9.0, 4.0);
    let mut structured = dense.clone();
    let frame = LocalTangentFrame::new(dense.mean().nav.pos);
    let h = |x: &FilterState| {
        let p = frame.ned_of(&x.nav.pos);
        let att = x.nav.q_b_to_n.scaled_axis() * 1000.0;
        DVector::from_fn(24, |i, _| {
            let k = (i / 2) as f64;
            if i % 2 == 0 {
                p.x * (1.0 + 0.1 * k) + p.z * 0.3 + x.extra[0]
            } else {
                p.y - 0.2 * k * p.z + att.z
            }
        })
    };
    let blocks: Vec<DMatrix<f64>> = (0..12)
        .map(|k| DMatrix::from_row_slice(2, 2, &[2.0 + k as f64 * 0.1, 0.3, 0.3, 1.5]))
        .collect();
    let low_rank = DMatrix::from_fn(24, 1, |i, _| 0.5 + 0.05 * i as f64);
    let mut r = low_rank.clone() * low_rank.transpose();
    for (k, b) in blocks.iter().enumerate() {
        r.view_mut((2 * k, 2 * k), (2, 2)).add_assign(b);
    }
    let z = DVector::from_fn(24, |i, _| ((i as f64) * 0.7).sin() * 3.0);
    let run = |ukf: &mut Ukf, noise: Noise| {
        let sigma = ukf.draw_sigma_points();
        let predicted = DMatrix::from_columns(&sigma.points.iter().map(&h).collect::<Vec<_>>());
        ukf.update_with_sigma(&sigma, &predicted, &z, &noise, None)
    };
    let a = run(&mut dense, Noise::Dense(r));
    let b = run(&mut structured, Noise::Structured { blocks, low_rank });
    assert!(a.accepted && b.accepted);
    assert!(
        (a.nis - b.nis).abs() < 1e-9 * a.nis,
        "{} vs {}",
        a.nis,
        b.nis
    );
    assert!(
        (&a.correction - &b.correction).norm() < 1e-9,
        "{}",
        (&a.correction - &b.correction).norm()
    );
    assert!((dense.covariance() - structured.covariance()).norm() < 1e-9);
}

#[test]
fn the_shared_column_forms_give_the_innovations_likeliest_shared_variance() {
    // Brute force over the dense covariance: -2 log L(s) = ν^T P(s)^-1 ν + log det P(s) with
    // P(s) = D W D^T + B + s u u^T, minimized on a fine grid of s.
    let ukf = filter_with_one_consider_state(2.0, 1.5);
    let sigma = ukf.clone().draw_sigma_points();
    let h = |s: &FilterState| {
        DVector::from_fn(12, |i, _| {
            s.nav.pos.lat_rad * 1e6 * (1.0 + 0.1 * i as f64) + s.extra[0] * (i % 3) as f64
        })
    };
    let predicted = DMatrix::from_columns(&sigma.points.iter().map(h).collect::<Vec<_>>());
    let blocks: Vec<DMatrix<f64>> = (0..6)
        .map(|k| DMatrix::from_row_slice(2, 2, &[1.0 + 0.1 * k as f64, 0.2, 0.2, 0.8]))
        .collect();
    let u = DVector::from_fn(12, |i, _| 0.4 + 0.1 * (i as f64).cos());
    let z_mean: DVector<f64> = predicted
        .column_iter()
        .zip(&sigma.wm)
        .map(|(c, w)| c * *w)
        .sum();
    let p1 = {
        let mut p = DMatrix::zeros(12, 12);
        for (c, w) in predicted.column_iter().zip(&sigma.wc) {
            let d = c - &z_mean;
            p += &d * d.transpose() * *w;
        }
        for (k, b) in blocks.iter().enumerate() {
            p.view_mut((2 * k, 2 * k), (2, 2)).add_assign(b);
        }
        p
    };
    let neg_log_likelihood = |nu: &DVector<f64>, s: f64| {
        let p = &p1 + &u * u.transpose() * s;
        let chol = p.cholesky().expect("positive definite");
        nu.dot(&chol.solve(nu)) + 2.0 * chol.l().diagonal().map(f64::ln).sum()
    };
    for (scale, expect_zero) in [(6.0, false), (0.3, true)] {
        let nu = &u * scale + DVector::from_fn(12, |i, _| 0.3 * ((i * 7) as f64).sin());
        let z = &z_mean + &nu;
        let (a, b) = ukf
            .shared_column_forms(&sigma, &predicted, &z, &blocks, &u)
            .expect("forms");
        let likeliest = ((b * b - a) / (a * a)).max(0.0);
        let best_s = (0..20000)
            .map(|k| k as f64 * 0.005)
            .min_by(|a, b| neg_log_likelihood(&nu, *a).total_cmp(&neg_log_likelihood(&nu, *b)))
            .expect("grid");
        if expect_zero {
            assert_eq!(likeliest, 0.0);
            assert_eq!(best_s, 0.0);
        } else {
            assert!(best_s > 4.0, "{best_s}");
            assert!(
                (likeliest - best_s).abs() < 0.01 * best_s,
                "{likeliest} vs {best_s}"
            );
        }
    }
}

#[test]
fn sigma_points_from_an_earlier_state_are_refused() {
    let mut ukf = filter_with_one_consider_state(1.0, 1.0);
    let stale = ukf.draw_sigma_points();
    ukf.inflate(&[0], 4.0);
    assert!((ukf.covariance()[(0, 0)] - 4.0).abs() < 1e-12);
    let predicted = DMatrix::zeros(1, stale.points.len());
    let outcome = ukf.update_with_sigma(
        &stale,
        &predicted,
        &DVector::zeros(1),
        &Noise::Dense(DMatrix::identity(1, 1)),
        None,
    );
    assert!(!outcome.accepted && outcome.rejection.expect("reason").contains("earlier state"));
}
