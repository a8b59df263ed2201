//! The geoid of a vertical datum, from PROJ's grids (`vanspr_geodesy::GeoidGrid`).

use std::path::Path;

pub use vanspr_geodesy::GeoidGrid;

use super::{IngestError, VerticalDatum};

/// The grid of a geoid datum, from PROJ's data directories: EGM96's `egm96_15.gtx` (Debian's
/// proj-data has it), EGM2008's `egm08_25.gtx` (proj-data does not ship it: put PROJ's file in
/// a data directory or PROJ_DATA).
pub fn grid_for_datum(datum: VerticalDatum) -> Result<GeoidGrid, IngestError> {
    let grid = match datum {
        VerticalDatum::Egm96 => GeoidGrid::egm96(),
        VerticalDatum::Egm2008 => GeoidGrid::egm2008(),
        VerticalDatum::Wgs84Ellipsoid => {
            return Err(IngestError::format(
                Path::new("(none)"),
                "ellipsoidal heights need no geoid",
            ))
        }
    };
    grid.map_err(|e| match e {
        vanspr_geodesy::GeoidError::Io { path, source } => IngestError::Io { path, source },
        vanspr_geodesy::GeoidError::Format { path, message } => {
            IngestError::Format { path, message }
        }
    })
}
