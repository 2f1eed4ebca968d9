//! MGRS 100 km squares as map frames (Autoware's `MGRS` projector): the UTM (WGS 84) of the
//! square's zone with the square's south-west corner as origin, i.e. east/north metres inside the
//! square are 0..100 000. As a PROJ string that is UTM with shifted false easting/northing:
//!
//! `+proj=tmerc +lat_0=0 +lon_0=<zone meridian> +k=0.9996 +x_0=<500000 − E0>
//!  +y_0=<(10000000 if south) − N0> +datum=WGS84 +units=m +no_defs +type=crs`
//!
//! where (E0, N0) is the square's corner in UTM metres. Squares are lettered by the AA scheme
//! (MGRS-New): columns A–H, J–R, S–Z for zones ≡ 1, 2, 0 (mod 3) from easting 100 km; rows
//! A–V (no I, O) repeating every 2 000 km from the equator, shifted by five letters in even
//! zones; the latitude band picks which 2 000 km cycle.

use super::datum::Ellipsoid;
use super::tmerc::TransverseMercator;

const ROWS: &[u8; 20] = b"ABCDEFGHJKLMNPQRSTUV";
const BANDS: &[u8; 20] = b"CDEFGHJKLMNPQRSTUVWX";
const COLUMNS: [&[u8; 8]; 3] = [b"ABCDEFGH", b"JKLMNPQR", b"STUVWXYZ"];

/// The PROJ string of the MGRS 100 km square `square`, e.g. `"54SUE"` (zone, latitude band,
/// column and row letters; case-insensitive), or why it is not one.
pub(crate) fn mgrs_square_tmerc(square: &str) -> Result<String, String> {
    let s = square.trim().to_ascii_uppercase();
    let digits = s.bytes().take_while(u8::is_ascii_digit).count();
    let letters = &s.as_bytes()[digits..];
    let zone: u32 = s[..digits]
        .parse()
        .ok()
        .filter(|z| (1..=60).contains(z) && digits <= 2)
        .ok_or_else(|| format!("{square:?}: an MGRS square starts with its UTM zone 1-60"))?;
    let [band, col, row] = letters else {
        return Err(format!(
            "{square:?}: an MGRS 100 km square is zone, band letter, column and row letters \
             (e.g. 54SUE), without coordinates"
        ));
    };
    if matches!(band, b'A' | b'B' | b'Y' | b'Z') {
        return Err(format!("{square:?}: polar (UPS) squares are not supported"));
    }
    let band_i = BANDS
        .iter()
        .position(|b| b == band)
        .ok_or_else(|| format!("{square:?}: {} is not a latitude band", *band as char))?;
    let set = COLUMNS[((zone - 1) % 3) as usize];
    let col_i = set.iter().position(|c| c == col).ok_or_else(|| {
        format!(
            "{square:?}: zone {zone} has columns {}",
            String::from_utf8_lossy(set)
        )
    })?;
    let row_i = ROWS
        .iter()
        .position(|r| r == row)
        .ok_or_else(|| format!("{square:?}: {} is not a row letter", *row as char))?;
    let e0 = (col_i as f64 + 1.0) * 100_000.0;
    let offset = if zone.is_multiple_of(2) { 5 } else { 0 };
    let row_n = ((row_i + 20 - offset) % 20) as f64 * 100_000.0;
    let south = band_i < 10;
    let false_n = if south { 10_000_000.0 } else { 0.0 };
    let lat_s = -80.0 + 8.0 * band_i as f64;
    let lat_n = if *band == b'X' { 84.0 } else { lat_s + 8.0 };

    // The 2 000 km cycle whose square overlaps the band most (cycles are 18° apart, bands 8°).
    let lon0 = zone as f64 * 6.0 - 183.0;
    let utm = TransverseMercator::new(Ellipsoid::WGS84, 0.0, 0.9996, 500_000.0, false_n);
    let lat_at = |n: f64| {
        utm.inverse(e0 + 50_000.0, n)
            .map_or(f64::NAN, |p| p.0.to_degrees())
    };
    let mut best: Option<(f64, f64)> = None;
    for k in 0..5 {
        let n0 = row_n + 2_000_000.0 * k as f64;
        let (a, b) = (lat_at(n0), lat_at(n0 + 100_000.0));
        let overlap = b.min(lat_n) - a.max(lat_s);
        if overlap > 0.0 && best.is_none_or(|(o, _)| overlap > o) {
            best = Some((overlap, n0));
        }
    }
    let (_, n0) = best.ok_or_else(|| {
        format!(
            "{square:?}: row {} does not reach band {}",
            *row as char, *band as char
        )
    })?;
    Ok(format!(
        "+proj=tmerc +lat_0=0 +lon_0={lon0} +k=0.9996 +x_0={} +y_0={} +datum=WGS84 +units=m \
         +no_defs +type=crs",
        500_000.0 - e0,
        false_n - n0
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn autoware_square_of_nishi_shinjuku() {
        // Autoware's sample maps are in 54SUE: UTM 54N E 300-400 km, N 3 900-4 000 km.
        assert_eq!(
            mgrs_square_tmerc("54SUE").unwrap(),
            "+proj=tmerc +lat_0=0 +lon_0=141 +k=0.9996 +x_0=200000 +y_0=-3900000 +datum=WGS84 \
             +units=m +no_defs +type=crs"
        );
        assert_eq!(
            mgrs_square_tmerc("54sue").unwrap(),
            mgrs_square_tmerc("54SUE").unwrap()
        );
    }

    #[test]
    fn squares_across_zones_and_hemispheres() {
        // (square, E0, N0 of its corner in its UTM zone). Squares and UTM of a point in each
        // from GeographicLib's GeoConvert (-m, -u): Paris 31UDQ (31N 452483 5411717), Rome 33TTG
        // (292335 4642016), Sydney 56HLH (56S 334369 6250948), New York 18TWL (583959 4507351),
        // 79.5 S 177 W 1CEM (1S 500000 1174221), 83.5 N 10 E 33XVN (436886 9275014), 0.5 S / N
        // 20 E 34MCE (34S 388724 9944726) / 34NCF (34N 388724 55274).
        for (sq, e0, n0) in [
            ("31UDQ", 400_000.0, 5_400_000.0),
            ("33TTG", 200_000.0, 4_600_000.0),
            ("56HLH", 300_000.0, 6_200_000.0),
            ("18TWL", 500_000.0, 4_500_000.0),
            ("01CEM", 500_000.0, 1_100_000.0),
            ("33XVN", 400_000.0, 9_200_000.0),
            ("34MCE", 300_000.0, 9_900_000.0),
            ("34NCF", 300_000.0, 0.0),
        ] {
            let d = mgrs_square_tmerc(sq).unwrap();
            assert!(
                d.contains(&format!("+x_0={} ", 500_000.0 - e0)),
                "{sq}: {d}"
            );
            let south = sq.as_bytes()[2] < b'N';
            let y0 = if south { 10_000_000.0 } else { 0.0 } - n0;
            assert!(d.contains(&format!("+y_0={y0} ")), "{sq}: {d}");
        }
        for bad in [
            "", "54", "54S", "54SUEE", "54SUE123", "61SUE", "0SUE", "54IUE", "54SAE", "54SUW",
            "32ZAA", "123SUE",
        ] {
            assert!(mgrs_square_tmerc(bad).is_err(), "{bad}");
        }
    }
}
