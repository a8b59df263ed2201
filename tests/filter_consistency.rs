//! The UKF on known answers before vision feeds it: a Monte Carlo of HG1700 runs
//! with synthetic 10 m position fixes, judged by ANEES against the chi-square band.

use nalgebra::{DMatrix, DVector, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_inertial::{ImuCorrections, NavState};
use vanspr_sim::{simulate_run, FlightProfile, RunSpec, SimulatedRun};
use vanspr_ukf::{
    anees_band_95, initial_estimate, nees, AugmentedPriors, FilterState, Measurement, StateLayout,
    Ukf, UkfOptions,
};

const FIX_SIGMA_M: f64 = 10.0;

fn approach_run(seed: u64) -> SimulatedRun {
    let mut profile = FlightProfile::approach(
        35.0,
        -117.5,
        700.0,
        (seed * 37 % 360) as f64,
        6.0 + (seed % 5) as f64,
        8.0,
    );
    profile.duration_s = 90.0;
    profile.rebuild();
    simulate_run(&RunSpec::hg1700("mc", profile, seed))
}

fn true_state(run: &SimulatedRun, row: usize) -> FilterState {
    let truth = run.log.truth.as_ref().expect("simulated runs carry truth");
    let t = &truth.tspi[row + 1];
    let bias = &truth.imu_errors.as_ref().expect("imu errors")[row];
    let r = t.rpy_deg.map(f64::to_radians);
    FilterState {
        nav: NavState {
            t_ns: t.t_ns,
            pos: Geodetic::from_degrees(t.lat_deg, t.lon_deg, t.h_m),
            v_ned_mps: t.v_ned_mps,
            q_b_to_n: quat_from_rpy(r.x, r.y, r.z),
        },
        imu: ImuCorrections {
            gyro_bias_radps: bias.bg_radps,
            accel_bias_mps2: bias.ba_mps2,
            gyro_scale_factor: run.gyro_scale_factor,
            accel_scale_factor: run.accel_scale_factor,
        },
        extra: DVector::zeros(0),
    }
}

fn fly(run: &SimulatedRun, seed: u64, fixes: bool) -> Epochs {
    let log = &run.log;
    let layout = StateLayout {
        scale_factors: true,
        ..StateLayout::core()
    };
    let model = log.imu.sensor.error_model();
    let (mean, cov) = initial_estimate(&log.run.init, &model, &layout, &AugmentedPriors::default())
        .expect("priors");
    let options = UkfOptions {
        weights: Default::default(),
        layout: layout.clone(),
    };
    let mut ukf = Ukf::new(mean, cov, options, model, log.imu.sensor.t_bs).expect("filter");
    let reference = LocalTangentFrame::new(Geodetic::from_degrees(
        log.run.init.lat_deg,
        log.run.init.lon_deg,
        log.run.init.h_m,
    ));
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1_000);
    let mut epochs = Vec::new();
    for (step, chunk) in log.imu.samples.chunks(10).enumerate() {
        ukf.propagate(chunk);
        if (step + 1) % 10 != 0 {
            continue;
        }
        let row = (step + 1) * 10 - 1;
        let truth = true_state(run, row);
        if fixes {
            let noise = Vector3::from_fn(|_, _| {
                FIX_SIGMA_M * Distribution::<f64>::sample(&StandardNormal, &mut rng)
            });
            let z = reference.ned_of(&truth.nav.pos) + noise;
            let h = |x: &FilterState| {
                Some(DVector::from_column_slice(
                    reference.ned_of(&x.nav.pos).as_slice(),
                ))
            };
            let outcome = ukf.update(&Measurement {
                z: DVector::from_column_slice(z.as_slice()),
                r: DMatrix::identity(3, 3) * FIX_SIGMA_M.powi(2),
                h: &h,
                nis_gate: None,
            });
            assert!(outcome.accepted, "{outcome:?}");
        }
        let error = truth.boxminus(&layout, ukf.mean());
        let n = nees(&error, ukf.covariance()).expect("positive definite covariance");
        epochs.push((n, error.fixed_rows::<2>(0).norm(), error[2].abs()));
    }
    epochs
}

/// Per 1 Hz epoch of one flight: (NEES, horizontal error m, vertical error m).
type Epochs = Vec<(f64, f64, f64)>;

/// Fly seeds `0..runs` with and without fixes, on both cores.
fn monte_carlo(runs: u64) -> Vec<(Epochs, Epochs)> {
    let seeds: Vec<u64> = (0..runs).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .chunks(seeds.len().div_ceil(2))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&seed| {
                            let run = approach_run(seed);
                            (fly(&run, seed, true), fly(&run, seed, false))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("monte carlo thread"))
            .collect()
    })
}

fn anees_by_epoch(runs: &[&Epochs]) -> Vec<f64> {
    (0..runs[0].len())
        .map(|k| runs.iter().map(|r| r[k].0).sum::<f64>() / runs.len() as f64)
        .collect()
}

fn fraction_inside(anees: &[f64], (lo, hi): (f64, f64)) -> f64 {
    anees.iter().filter(|a| (lo..=hi).contains(*a)).count() as f64 / anees.len() as f64
}

fn mean_and_sd(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (
        mean,
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt(),
    )
}

// 200 runs, not the 50 the issue names: every 50-run block shares one draw of the 12 nearly
// unobservable sensor states (biases, scale factors) across all its epochs, so a block's
// ANEES curve sits high or low as a whole. Blocks of 50 are printed for comparison.
#[test]
fn hg1700_ukf_covariance_covers_its_errors_by_anees() {
    const RUNS: u64 = 200;
    const DIM: usize = 21;
    let results = monte_carlo(RUNS);
    for (label, pick) in [("position fixes", 0usize), ("free inertial", 1)] {
        let flights: Vec<&Epochs> = results
            .iter()
            .map(|r| if pick == 0 { &r.0 } else { &r.1 })
            .collect();
        for block in flights.chunks(50) {
            let a = anees_by_epoch(block);
            let band50 = anees_band_95(DIM, 50);
            eprintln!(
                "{label}, 50-run block: mean ANEES {:.2}, {:.0} % of epochs inside [{:.2}, {:.2}]",
                a.iter().sum::<f64>() / a.len() as f64,
                100.0 * fraction_inside(&a, band50),
                band50.0,
                band50.1
            );
        }
        let anees = anees_by_epoch(&flights);
        let band = anees_band_95(DIM, RUNS as usize);
        let inside = fraction_inside(&anees, band);
        eprintln!(
            "{label}, {RUNS} runs: mean ANEES {:.2}, {:.0} % of epochs inside [{:.2}, {:.2}]",
            anees.iter().sum::<f64>() / anees.len() as f64,
            100.0 * inside,
            band.0,
            band.1
        );
        assert!(
            inside >= 0.9,
            "{label}: {:.0} % of epochs inside {band:?}: {anees:?}",
            100.0 * inside
        );
    }
    for t in [60usize, 90] {
        let (h, h_sd) = mean_and_sd(results.iter().map(|r| r.1[t - 1].1));
        let (v, v_sd) = mean_and_sd(results.iter().map(|r| r.1[t - 1].2));
        eprintln!("free inertial at {t} s ({RUNS} HG1700 runs, default handoff): horizontal {h:.1} m (sd {h_sd:.1}), vertical {v:.1} m (sd {v_sd:.1})");
    }
}
