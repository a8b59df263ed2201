//! The map index (format version 3): features of the orthoimagery, each with its 3D point on
//! the terrain, bucketed on a grid of cells so that a region can be searched without the
//! rest. It is what a lost aircraft matches its rectified frames against (global capture).
//!
//! A level holds one imagery layer's features at one texel size. Sections (level k, in the
//! order of `metadata.map_index`):
//! - `map_index/<k>/features`: per feature five f32, north, east, down (local frame metres,
//!   the terrain's height under it), SIFT support diameter (metres), detector response;
//! - `map_index/<k>/descriptors`: per feature 128 u8, its SIFT descriptor;
//! - `map_index/<k>/cells`: u32, `columns x rows + 1` starts: the features of cell c (row-major
//!   from the north-west) are `starts[c]..starts[c + 1]`.

use serde::{Deserialize, Serialize};

use crate::package::Section;

/// Bytes of one feature's descriptor.
pub const DESCRIPTOR_BYTES: usize = 128;
const FEATURE_BYTES: usize = 20;

/// A level's entry in the metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapIndexLevel {
    /// The imagery layer it was described from.
    pub layer: usize,
    /// Texel size of the image described, metres (the layer's texel, doubled per pyramid
    /// level).
    pub texel_m: f64,
    /// Number of features.
    pub features: usize,
    /// Local north of the cell grid's top edge, metres.
    pub north_m: f64,
    /// Local east of its left edge, metres.
    pub west_m: f64,
    /// Side of a cell, metres.
    pub cell_m: f64,
    /// Cell columns and rows.
    pub cells: [usize; 2],
    /// 1-sigma horizontal error of a feature's point, metres: its localization (half a texel
    /// of its scale) and its source's stated CE90, combined.
    pub sigma_h_m: f64,
    /// 1-sigma vertical error of a feature's point, metres: the elevation's stated LE90.
    pub sigma_v_m: f64,
}

/// One feature: its point and scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapFeature {
    /// North, east, down of its point on the terrain, local frame metres.
    pub point_ned_m: [f32; 3],
    /// SIFT support diameter on the ground, metres.
    pub size_m: f32,
    /// Detector response.
    pub response: f32,
}

/// One level: its entry, features in cell order, their descriptors and the cell starts.
#[derive(Clone, Debug, PartialEq)]
pub struct MapLevel {
    /// The metadata entry.
    pub info: MapIndexLevel,
    /// The features, cell by cell.
    pub features: Vec<MapFeature>,
    /// Their descriptors, `DESCRIPTOR_BYTES` each, in the same order.
    pub descriptors: Vec<u8>,
    starts: Vec<u32>,
}

impl MapIndexLevel {
    /// The cell (row-major index) of a point, or None outside the grid.
    fn cell_of(&self, north_m: f64, east_m: f64) -> Option<usize> {
        let row = ((self.north_m - north_m) / self.cell_m).floor();
        let col = ((east_m - self.west_m) / self.cell_m).floor();
        let [columns, rows] = self.cells;
        (row >= 0.0 && col >= 0.0 && (row as usize) < rows && (col as usize) < columns)
            .then(|| row as usize * columns + col as usize)
    }
}

impl MapLevel {
    /// A level from features in any order (with their descriptors): sorted into cells of
    /// `info`'s grid; features outside the grid are dropped. `info.features` is set here.
    pub fn new(
        mut info: MapIndexLevel,
        features: Vec<(MapFeature, [u8; DESCRIPTOR_BYTES])>,
    ) -> Self {
        let mut keyed: Vec<(usize, MapFeature, [u8; DESCRIPTOR_BYTES])> = features
            .into_iter()
            .filter_map(|(f, d)| {
                let [n, e, _] = f.point_ned_m.map(f64::from);
                info.cell_of(n, e).map(|c| (c, f, d))
            })
            .collect();
        // Stable: within a cell the features keep the order they came in (deterministic).
        keyed.sort_by_key(|(c, _, _)| *c);
        let cells = info.cells[0] * info.cells[1];
        let mut starts = vec![0u32; cells + 1];
        for (c, _, _) in &keyed {
            starts[c + 1] += 1;
        }
        for c in 0..cells {
            starts[c + 1] += starts[c];
        }
        info.features = keyed.len();
        Self {
            info,
            features: keyed.iter().map(|(_, f, _)| *f).collect(),
            descriptors: keyed.iter().flat_map(|(_, _, d)| *d).collect(),
            starts,
        }
    }

    /// The indices of the features in the cells that meet the box [min north, min east,
    /// max north, max east] (metres): every feature inside it, and some around it.
    pub fn in_area(&self, area_ne_m: [f64; 4]) -> Vec<usize> {
        let info = &self.info;
        let [columns, rows] = info.cells;
        if columns == 0 || rows == 0 {
            return vec![];
        }
        let clamp = |x: f64, n: usize| x.floor().clamp(0.0, n as f64 - 1.0) as usize;
        let [n0, e0, n1, e1] = area_ne_m;
        if n1 < info.north_m - rows as f64 * info.cell_m
            || n0 > info.north_m
            || e1 < info.west_m
            || e0 > info.west_m + columns as f64 * info.cell_m
        {
            return vec![];
        }
        let (row0, row1) = (
            clamp((info.north_m - n1) / info.cell_m, rows),
            clamp((info.north_m - n0) / info.cell_m, rows),
        );
        let (col0, col1) = (
            clamp((e0 - info.west_m) / info.cell_m, columns),
            clamp((e1 - info.west_m) / info.cell_m, columns),
        );
        let mut out = Vec::new();
        for row in row0..=row1 {
            let (a, b) = (row * columns + col0, row * columns + col1 + 1);
            out.extend(self.starts[a] as usize..self.starts[b] as usize);
        }
        out
    }

    /// Feature `i`'s descriptor.
    pub fn descriptor(&self, i: usize) -> &[u8] {
        &self.descriptors[i * DESCRIPTOR_BYTES..(i + 1) * DESCRIPTOR_BYTES]
    }

    /// The level's sections, as level `k` of the package.
    pub fn sections(&self, k: usize) -> Vec<Section> {
        let features = self
            .features
            .iter()
            .flat_map(|f| {
                let [n, e, d] = f.point_ned_m;
                [n, e, d, f.size_m, f.response]
            })
            .flat_map(f32::to_le_bytes)
            .collect();
        vec![
            Section {
                name: format!("map_index/{k}/features"),
                bytes: features,
            },
            Section {
                name: format!("map_index/{k}/descriptors"),
                bytes: self.descriptors.clone(),
            },
            Section {
                name: format!("map_index/{k}/cells"),
                bytes: self.starts.iter().flat_map(|s| s.to_le_bytes()).collect(),
            },
        ]
    }

    /// Level `k` from its sections' bytes, checked against its entry: sizes, finite values,
    /// cell starts that count up to the features, and each feature inside its own cell.
    pub fn decode(
        info: &MapIndexLevel,
        k: usize,
        features: &[u8],
        descriptors: &[u8],
        cells: &[u8],
    ) -> Result<Self, String> {
        let n = info.features;
        let cell_count = info.cells[0]
            .checked_mul(info.cells[1])
            .filter(|c| *c <= 1 << 24)
            .ok_or_else(|| format!("map index level {k}: {:?} cells", info.cells))?;
        let sane = info.texel_m > 0.0
            && info.cell_m > 0.0
            && info.sigma_h_m >= 0.0
            && info.sigma_v_m >= 0.0
            && info.north_m.is_finite()
            && info.west_m.is_finite();
        if !sane {
            return Err(format!(
                "map index level {k}: texel {} m, cell {} m, sigmas {} / {} m, grid at {} N {} E",
                info.texel_m,
                info.cell_m,
                info.sigma_h_m,
                info.sigma_v_m,
                info.north_m,
                info.west_m
            ));
        }
        if features.len() != n * FEATURE_BYTES
            || descriptors.len() != n * DESCRIPTOR_BYTES
            || cells.len() != (cell_count + 1) * 4
        {
            return Err(format!(
                "map index level {k}: {} feature, {} descriptor and {} cell bytes for {n} features in {cell_count} cells",
                features.len(),
                descriptors.len(),
                cells.len()
            ));
        }
        let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let parsed: Vec<MapFeature> = features
            .chunks_exact(FEATURE_BYTES)
            .map(|c| MapFeature {
                point_ned_m: [f(&c[0..4]), f(&c[4..8]), f(&c[8..12])],
                size_m: f(&c[12..16]),
                response: f(&c[16..20]),
            })
            .collect();
        let starts: Vec<u32> = cells
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if starts[0] != 0
            || starts[cell_count] as usize != n
            || starts.windows(2).any(|w| w[0] > w[1])
        {
            return Err(format!(
                "map index level {k}: the cell starts do not count up from 0 to its {n} features"
            ));
        }
        for c in 0..cell_count {
            let (first, end) = (starts[c] as usize, starts[c + 1] as usize);
            for (i, p) in parsed.iter().enumerate().take(end).skip(first) {
                let [north, east, down] = p.point_ned_m.map(f64::from);
                if !(down.is_finite() && p.size_m.is_finite() && p.response.is_finite())
                    || info.cell_of(north, east) != Some(c)
                {
                    return Err(format!(
                        "map index level {k}: feature {i} ({north} N, {east} E, {down} D) is not a finite point of its cell {c}"
                    ));
                }
            }
        }
        Ok(Self {
            info: info.clone(),
            features: parsed,
            descriptors: descriptors.to_vec(),
            starts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> MapIndexLevel {
        MapIndexLevel {
            layer: 0,
            texel_m: 2.0,
            features: 0,
            north_m: 100.0,
            west_m: -100.0,
            cell_m: 50.0,
            cells: [4, 4],
            sigma_h_m: 1.5,
            sigma_v_m: 3.0,
        }
    }

    fn feature(north: f32, east: f32, tag: u8) -> (MapFeature, [u8; DESCRIPTOR_BYTES]) {
        (
            MapFeature {
                point_ned_m: [north, east, -20.0],
                size_m: 4.0,
                response: 0.01,
            },
            [tag; DESCRIPTOR_BYTES],
        )
    }

    /// A feature is found by any box that contains it and by no box whose cells miss it; one
    /// outside the grid is dropped; the sections read back to the same level.
    #[test]
    fn features_are_found_by_area_and_survive_their_sections() {
        let level = MapLevel::new(
            info(),
            vec![
                feature(90.0, -90.0, 1), // cell 0
                feature(-90.0, 90.0, 2), // cell 15
                feature(10.0, 10.0, 3),  // row 1, column 2: cell 6
                feature(500.0, 0.0, 4),  // off the grid
                feature(95.0, -60.0, 5), // cell 0
            ],
        );
        assert_eq!(level.info.features, 4);
        let tags = |ids: Vec<usize>| {
            let mut t: Vec<u8> = ids.iter().map(|&i| level.descriptor(i)[0]).collect();
            t.sort();
            t
        };
        assert_eq!(tags(level.in_area([80.0, -95.0, 99.0, -55.0])), vec![1, 5]);
        assert_eq!(tags(level.in_area([0.0, 0.0, 20.0, 20.0])), vec![3]);
        assert_eq!(
            tags(level.in_area([-1e4, -1e4, 1e4, 1e4])),
            vec![1, 2, 3, 5]
        );
        assert!(level.in_area([200.0, 200.0, 300.0, 300.0]).is_empty());
        let sections = level.sections(0);
        let back = MapLevel::decode(
            &level.info,
            0,
            &sections[0].bytes,
            &sections[1].bytes,
            &sections[2].bytes,
        )
        .expect("reads back");
        assert_eq!(back, level);
    }

    /// A feature moved out of its cell, a cell count that does not add up, or a short
    /// section is refused by what it is.
    #[test]
    fn a_damaged_level_is_refused() {
        let level = MapLevel::new(
            info(),
            vec![feature(90.0, -90.0, 1), feature(10.0, 10.0, 3)],
        );
        let s = level.sections(2);
        let mut moved = s[0].bytes.clone();
        moved[0..4].copy_from_slice(&(-90.0f32).to_le_bytes());
        let err = MapLevel::decode(&level.info, 2, &moved, &s[1].bytes, &s[2].bytes)
            .expect_err("refused");
        assert!(err.contains("not a finite point of its cell"), "{err}");
        let mut cells = s[2].bytes.clone();
        cells[4..8].copy_from_slice(&7u32.to_le_bytes());
        let err = MapLevel::decode(&level.info, 2, &s[0].bytes, &s[1].bytes, &cells)
            .expect_err("refused");
        assert!(err.contains("cell starts"), "{err}");
        let err = MapLevel::decode(&level.info, 2, &s[0].bytes, &s[1].bytes[1..], &s[2].bytes)
            .expect_err("refused");
        assert!(err.contains("map index level 2"), "{err}");
    }
}
