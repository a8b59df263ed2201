//! How the ground looks different from its orthoimage: another date, another season, another
//! sensor. SIFT is invariant to a global gain and gamma, so those alone leave a truth frame
//! far easier to match than a real one (the truth-frames test compares it with the real Brighton photos):
//! the truth imagery also changes its content in places (land cover, crops, vehicles: discs
//! whose texture is replaced by texture from elsewhere in the image), its contrast relations
//! locally (a gamma that varies over hundreds of metres, as vegetation and soil respond
//! differently to season and spectral band), and gains texel-scale detail the ortho lacks.

use rand_chacha::ChaCha8Rng;
use vanspr_world::imagery::{tile_layer, untile, Raster};
use vanspr_world::World;

use crate::{standard_normal, uniform};

/// The appearance change of a truth world's imagery (frozen defaults in
/// `WorldErrors::frozen`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AppearanceChange {
    /// Fraction of the imagery's area whose content changed.
    pub changed_area_fraction: f64,
    /// Radius range of the changed discs, metres (uniform).
    pub changed_radius_m: [f64; 2],
    /// Amplitude of ln(gamma) of the spatially varying gamma.
    pub gamma_log_amplitude: f64,
    /// Its wavelength, metres.
    pub gamma_wavelength_m: f64,
    /// Texel noise of the live scene, gray levels (standard deviation).
    pub texel_noise_sd: f64,
}

impl AppearanceChange {
    /// No change (the orthoimage as it is).
    pub fn none() -> Self {
        Self {
            changed_area_fraction: 0.0,
            changed_radius_m: [10.0, 40.0],
            gamma_log_amplitude: 0.0,
            gamma_wavelength_m: 400.0,
            texel_noise_sd: 0.0,
        }
    }
}

/// Change `world`'s imagery by `change`, layer by layer (each its own source, so its own
/// changes): the finest level, then the layer re-tiled with the package's own pyramids.
/// Coverage is not changed.
/// The changed world holds its imagery in memory; an error where the model's cannot be read.
pub fn change_appearance(
    world: &mut World,
    change: &AppearanceChange,
    rng: &mut ChaCha8Rng,
) -> Result<(), vanspr_world::PackageError> {
    if *change == AppearanceChange::none() {
        return Ok(());
    }
    let mut layers = world.imagery.layers()?;
    for (layer, tiles) in world.metadata.imagery_layers.iter().zip(&mut layers) {
        let [w, h] = layer.size;
        let mut image = untile(tiles, layer.tile_texels, layer.tiles[0], w, h);
        change_image(&mut image, layer.texel_m, change, rng);
        if let Some((_, _, changed)) = tile_layer(&image) {
            *tiles = changed;
        }
    }
    world.imagery = vanspr_world::Imagery::resident(layers);
    Ok(())
}

/// Change the finest level of a layer (texels of `texel_m`) in place.
fn change_image(image: &mut Raster, texel_m: f64, change: &AppearanceChange, rng: &mut ChaCha8Rng) {
    let (w, h) = (image.width, image.height);
    let (luma, coverage) = (&mut image.gray, &image.coverage);
    let original = luma.clone();
    let mut value: Vec<f64> = original.iter().map(|&l| l as f64).collect();

    // Changed content: discs filled from elsewhere, with a soft edge of a fifth of the radius.
    let mean_radius_texels =
        0.5 * (change.changed_radius_m[0] + change.changed_radius_m[1]) / texel_m;
    let discs = (change.changed_area_fraction * (w * h) as f64
        / (std::f64::consts::PI * mean_radius_texels * mean_radius_texels))
        .round() as usize;
    for _ in 0..discs {
        let (cx, cy) = (uniform(rng) * w as f64, uniform(rng) * h as f64);
        let radius = (change.changed_radius_m[0]
            + (change.changed_radius_m[1] - change.changed_radius_m[0]) * uniform(rng))
            / texel_m;
        let (sx, sy) = (uniform(rng) * w as f64, uniform(rng) * h as f64);
        let r = radius.ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let d = ((dx * dx + dy * dy) as f64).sqrt();
                let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                let (u, v) = (sx as i64 + dx, sy as i64 + dy);
                if d > radius
                    || [x, u].iter().any(|c| *c < 0 || *c >= w as i64)
                    || [y, v].iter().any(|c| *c < 0 || *c >= h as i64)
                {
                    continue;
                }
                let (to, from) = ((y as usize) * w + x as usize, (v as usize) * w + u as usize);
                if coverage[from] == 0 {
                    continue;
                }
                let blend = ((radius - d) / (0.2 * radius).max(1.0)).min(1.0);
                value[to] = (1.0 - blend) * value[to] + blend * original[from] as f64;
            }
        }
    }

    // Local contrast: gamma varying over `gamma_wavelength_m`, then texel detail.
    let k = std::f64::consts::TAU / (change.gamma_wavelength_m / texel_m);
    let phases: Vec<f64> = (0..4)
        .map(|_| uniform(rng) * std::f64::consts::TAU)
        .collect();
    for y in 0..h {
        for x in 0..w {
            let field = 0.5
                * ((k * x as f64 + phases[0]).sin() * (0.7 * k * y as f64 + phases[1]).cos()
                    + (0.8 * k * y as f64 + phases[2]).sin()
                        * (0.6 * k * x as f64 + phases[3]).cos());
            let gamma = (change.gamma_log_amplitude * field).exp();
            let i = y * w + x;
            let lit = 255.0 * (value[i] / 255.0).clamp(0.0, 1.0).powf(gamma);
            value[i] = lit + standard_normal(rng) * change.texel_noise_sd;
        }
    }
    for (l, v) in luma.iter_mut().zip(&value) {
        *l = v.round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::SeedableRng;

    /// No change leaves the imagery byte for byte; the frozen change alters about the stated
    /// area in content, keeps the mean brightness near, and the coarser level follows.
    #[test]
    fn the_appearance_changes_what_it_says_and_nothing_when_off() {
        let world = vanspr_fixtures::sample_world("worlds/range/range.toml");
        let mut same = world.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        change_appearance(&mut same, &AppearanceChange::none(), &mut rng).expect("in memory");
        assert_eq!(same.imagery, world.imagery);

        // Content alone: about the stated fraction of the covered texels is replaced.
        let change = AppearanceChange {
            changed_area_fraction: 0.25,
            ..AppearanceChange::none()
        };
        let mut changed = world.clone();
        change_appearance(&mut changed, &change, &mut rng).expect("readable");
        let finest = |w: &World| {
            let l = &w.metadata.imagery_layers[0];
            untile(
                &w.imagery.layer(0).expect("readable"),
                l.tile_texels,
                l.tiles[0],
                l.size[0],
                l.size[1],
            )
        };
        let original = finest(&world);
        let (before, cover) = (&original.gray, &original.coverage);
        let after = &finest(&changed).gray;
        let covered: Vec<usize> = (0..before.len()).filter(|&i| cover[i] != 0).collect();
        let differ = covered.iter().filter(|&&i| after[i] != before[i]).count() as f64
            / covered.len() as f64;
        assert!((0.15..0.3).contains(&differ), "{differ}");
        // The frozen change: contrast and detail everywhere, the mean brightness kept near.
        let mut frozen = world.clone();
        change_appearance(
            &mut frozen,
            &crate::WorldErrors::frozen().appearance,
            &mut rng,
        )
        .expect("readable");
        let mean =
            |v: &[u8]| covered.iter().map(|&i| v[i] as f64).sum::<f64>() / covered.len() as f64;
        let frozen_image = finest(&frozen);
        let moved = mean(&frozen_image.gray) - mean(before);
        assert!(moved.abs() < 15.0, "mean moved {moved}");
        let unchanged = covered
            .iter()
            .filter(|&&i| frozen_image.gray[i] == before[i])
            .count();
        assert!((unchanged as f64) < 0.1 * covered.len() as f64);
        assert_ne!(
            changed.imagery.tile(0, 0).expect("readable").expect("a tile")[1].0,
            world.imagery.tile(0, 0).expect("readable").expect("a tile")[1].0,
            "the coarser level follows"
        );
    }
}
