//! DTED levels 0-2 (MIL-PRF-89020B): a User Header Label, a Data Set Identification and an
//! Accuracy record, then one data record per meridian (west to east) of signed-magnitude
//! heights from south to north, each record with its own checksum. Heights are EGM96;
//! −32767 marks a void.

use std::path::Path;

use super::{fill_voids, Heightfield, IngestError, VerticalDatum};

const UHL_LEN: usize = 80;
const DSI_LEN: usize = 648;
const ACC_LEN: usize = 2700;
const HEADER_LEN: usize = UHL_LEN + DSI_LEN + ACC_LEN;
const SENTINEL: u8 = 0xAA;
const VOID: i16 = -32767;

fn ascii(bytes: &[u8], from: usize, len: usize) -> &str {
    std::str::from_utf8(&bytes[from..from + len]).unwrap_or("")
}

/// DDDMMSSH (degrees, minutes, seconds, hemisphere) to signed degrees.
fn angle(field: &str) -> Option<f64> {
    let (digits, hemisphere) = field.split_at(field.len().checked_sub(1)?);
    let value: u32 = digits.trim().parse().ok()?;
    let degrees = (value / 10_000) as f64
        + ((value / 100) % 100) as f64 / 60.0
        + (value % 100) as f64 / 3600.0;
    match hemisphere {
        "N" | "E" => Some(degrees),
        "S" | "W" => Some(-degrees),
        _ => None,
    }
}

fn signed_magnitude(hi: u8, lo: u8) -> i16 {
    let raw = u16::from_be_bytes([hi, lo]);
    let magnitude = (raw & 0x7FFF) as i16;
    if raw & 0x8000 != 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// One data record (a meridian of posts, south first), checked by its sentinel and checksum;
/// None for a void post.
fn data_record(record: &[u8], rows: usize) -> Result<Vec<Option<f32>>, String> {
    let record_len = record.len();
    if record[0] != SENTINEL {
        return Err(format!("sentinel is 0x{:02X}, expected 0xAA", record[0]));
    }
    let stored = u32::from_be_bytes([
        record[record_len - 4],
        record[record_len - 3],
        record[record_len - 2],
        record[record_len - 1],
    ]);
    let sum = record[..record_len - 4]
        .iter()
        .map(|b| *b as u32)
        .fold(0u32, u32::wrapping_add);
    if stored != sum {
        return Err(format!("checksum {stored} does not match the data ({sum})"));
    }
    Ok((0..rows)
        .map(|i| {
            let h = signed_magnitude(record[8 + 2 * i], record[9 + 2 * i]);
            (h != VOID).then_some(h as f32)
        })
        .collect())
}

/// Read a DTED file; voids are filled by interpolation and counted.
pub fn read_dted(path: &Path) -> Result<Heightfield, IngestError> {
    let bytes = vanspr_files::read_regular(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |m: String| IngestError::format(path, m);
    if bytes.len() < HEADER_LEN
        || &bytes[0..3] != b"UHL"
        || &bytes[UHL_LEN..UHL_LEN + 3] != b"DSI"
        || &bytes[UHL_LEN + DSI_LEN..UHL_LEN + DSI_LEN + 3] != b"ACC"
    {
        return Err(bad(
            "not a DTED file: expected UHL, DSI and ACC records at the start".into(),
        ));
    }
    let west_lon_deg = angle(ascii(&bytes, 4, 8)).ok_or_else(|| {
        bad(format!(
            "UHL: bad longitude origin {:?}",
            ascii(&bytes, 4, 8)
        ))
    })?;
    let south_lat_deg = angle(ascii(&bytes, 12, 8)).ok_or_else(|| {
        bad(format!(
            "UHL: bad latitude origin {:?}",
            ascii(&bytes, 12, 8)
        ))
    })?;
    let tenths = |from: usize| {
        ascii(&bytes, from, 4)
            .trim()
            .parse::<u32>()
            .ok()
            .filter(|v| *v > 0)
    };
    let lon_interval =
        tenths(20).ok_or_else(|| bad("UHL: bad longitude interval".into()))? as f64 / 36_000.0;
    let lat_interval =
        tenths(24).ok_or_else(|| bad("UHL: bad latitude interval".into()))? as f64 / 36_000.0;
    let count = |from: usize| {
        ascii(&bytes, from, 4)
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|v| *v >= 2)
    };
    let columns = count(47).ok_or_else(|| bad("UHL: bad number of longitude lines".into()))?;
    let rows = count(51).ok_or_else(|| bad("UHL: bad number of latitude points".into()))?;
    let record_len = 8 + 2 * rows + 4;
    let expected = HEADER_LEN + columns * record_len;
    if bytes.len() < expected {
        return Err(bad(format!(
            "truncated: {} bytes, {columns} records of {record_len} bytes need {expected}",
            bytes.len()
        )));
    }
    let mut posts: Vec<Option<f32>> = vec![None; rows * columns];
    for col in 0..columns {
        let record = &bytes[HEADER_LEN + col * record_len..HEADER_LEN + (col + 1) * record_len];
        let column =
            data_record(record, rows).map_err(|m| bad(format!("data record {col}: {m}")))?;
        for (i, h) in column.into_iter().enumerate() {
            posts[(rows - 1 - i) * columns + col] = h;
        }
    }
    let (heights_m, voids_filled) =
        fill_voids(columns, rows, posts).ok_or_else(|| bad("every post is a void".into()))?;
    Ok(Heightfield {
        width: columns,
        height: rows,
        heights_m,
        north_lat_deg: south_lat_deg + (rows - 1) as f64 * lat_interval,
        west_lon_deg,
        lat_spacing_deg: lat_interval,
        lon_spacing_deg: lon_interval,
        datum: VerticalDatum::Egm96,
        voids_filled,
        positions_deg: None,
        first_post: [0, 0],
        grid_posts: [columns, rows],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_angles_and_signed_magnitude_decode() {
        assert_eq!(angle("0060000E"), Some(6.0));
        assert_eq!(angle("0003000S"), Some(-0.5));
        assert_eq!(angle("1170000X"), None);
        assert_eq!(signed_magnitude(0x80, 0x05), -5);
        assert_eq!(signed_magnitude(0x07, 0xBB), 1979);
        assert_eq!(signed_magnitude(0xFF, 0xFF), VOID);
    }
}
