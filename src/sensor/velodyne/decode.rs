//! One packet → points: per-channel firing time, azimuth interpolation inside a block,
//! calibration, range filter, return flags.

use super::point::{Point, RETURN_LAST, RETURN_STRONGEST};
use super::raw::{RawPacket, BLOCKS, BLOCK_LEN, CHANNELS};
use super::{Calibration, Model, ReturnFilter, ReturnMode};

const HOUR_NS: i64 = 3_600_000_000_000;
const CDEG_TO_RAD: f32 = std::f32::consts::PI / 18000.0;
/// Block-to-block azimuth steps above this (0.01°) are not a rotation (corrupt or a jump):
/// the previous step is used instead. 10° per block would be > 15 000 RPM.
const MAX_BLOCK_STEP_CDEG: u16 = 1000;

/// Per-channel tables, one array per quantity: a firing's 32 channels are computed lane by
/// lane over fixed-size arrays, which the compiler vectorises.
#[derive(Debug, Clone, Copy, Default)]
struct Channels {
    /// Firing time inside the block / block duration.
    frac: [f32; CHANNELS],
    cos_vert: [f32; CHANNELS],
    sin_vert: [f32; CHANNELS],
    rot_cdeg: [f32; CHANNELS],
    /// cos and sin of −rot_correction.
    cos_rot: [f32; CHANNELS],
    sin_rot: [f32; CHANNELS],
    dist_correction_m: [f32; CHANNELS],
    vert_offset_m: [f32; CHANNELS],
    horiz_offset_m: [f32; CHANNELS],
    laser_id: [u8; CHANNELS],
    ring: [u8; CHANNELS],
    /// Two-point correction (ROS `dist_correction_x`, `_y`), metres; a laser without it has
    /// both equal to `dist_correction_m`, which makes the correction 0.
    dist_correction_x_m: [f32; CHANNELS],
    dist_correction_y_m: [f32; CHANNELS],
}

/// One block's channels after calibration, lane by lane.
#[derive(Clone)]
struct Lanes {
    x_m: [f32; CHANNELS],
    y_m: [f32; CHANNELS],
    z_m: [f32; CHANNELS],
    range_m: [f32; CHANNELS],
    azimuth_deg: [f32; CHANNELS],
    intensity: [u8; CHANNELS],
    /// A return inside the range limits.
    valid: [bool; CHANNELS],
}

/// Precomputed tables for one model + calibration + range filter.
#[derive(Debug, Clone)]
pub(crate) struct Decoder {
    pub(crate) model: Model,
    channels: Channels,
    /// Elevation of each row, degrees, row 0 highest.
    pub(crate) row_elevation_deg: Vec<f32>,
    /// Firing time of (firing index, channel) after the packet stamp, ns.
    offset_ns: [[i64; CHANNELS]; BLOCKS],
    /// Largest |corrected azimuth − block azimuth| a point can have, 0.01°.
    pub(crate) max_point_shift_cdeg: f32,
    distance_resolution_m: f32,
    min_range_m: f32,
    max_range_m: f32,
    filter: ReturnFilter,
    /// cos, sin of every 0.01° step (fixed size: indexing needs no bounds check).
    trig: &'static [(f32, f32); 36000],
    /// Some laser has a two-point distance correction.
    two_point: bool,
}

/// Packet stamp in ns since the epoch: the recorder stamp gives the hour, the sensor the µs
/// inside it. When the two straddle an hour boundary the nearer hour wins (the sensor stamp is
/// within half an hour of the recorder's).
pub fn anchor_stamp_ns(recorder_stamp_ns: i64, toh_us: u32) -> i64 {
    let hour = HOUR_NS as i128;
    let rec = recorder_stamp_ns as i128;
    let mut t = rec.div_euclid(hour) * hour + toh_us as i128 * 1000;
    let diff = t - rec;
    if diff > hour / 2 {
        t -= hour;
    } else if diff < -hour / 2 {
        t += hour;
    }
    t.clamp(i64::MIN as i128, i64::MAX as i128) as i64
}

/// cos, sin of every 0.01° azimuth step, computed once per process: `labeler run` makes a
/// decoder for every stretch of due rotations (hundreds per drive), and the 36 000 sincos of a
/// table cost more than decoding the rotation.
fn trig_table() -> &'static [(f32, f32); 36000] {
    static TABLE: std::sync::OnceLock<Box<[(f32, f32); 36000]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut trig = Box::new([(1f32, 0f32); 36000]);
        for (i, t) in trig.iter_mut().enumerate() {
            let a = (i as f64 / 100.0).to_radians();
            *t = (a.cos() as f32, a.sin() as f32);
        }
        trig
    })
}

impl Decoder {
    /// `calibration` must hold the model's laser count (`Calibration::check_model`).
    pub(crate) fn new(
        model: Model,
        calibration: &Calibration,
        min_range_m: f64,
        max_range_m: f64,
        filter: ReturnFilter,
    ) -> Decoder {
        let rows = calibration.rows();
        let mut ring_of_laser = vec![0u8; rows.len()];
        for (row, &laser) in rows.iter().enumerate() {
            ring_of_laser[laser] = row as u8;
        }
        let row_elevation_deg = rows
            .iter()
            .map(|&l| calibration.lasers[l].vert_correction_rad.to_degrees() as f32)
            .collect();
        let mut c = Channels::default();
        let mut max_rot_cdeg = 0f32;
        for ch in 0..CHANNELS {
            let laser_id = model.laser_of_channel(ch);
            c.frac[ch] = (model.channel_offset_us(ch) / model.block_duration_us()) as f32;
            c.cos_rot[ch] = 1.0;
            let Some(l) = calibration.lasers.get(laser_id) else {
                continue;
            };
            c.cos_vert[ch] = l.vert_correction_rad.cos() as f32;
            c.sin_vert[ch] = l.vert_correction_rad.sin() as f32;
            c.rot_cdeg[ch] = (l.rot_correction_rad.to_degrees() * 100.0) as f32;
            c.cos_rot[ch] = l.rot_correction_rad.cos() as f32;
            c.sin_rot[ch] = -l.rot_correction_rad.sin() as f32;
            c.dist_correction_m[ch] = l.dist_correction_m as f32;
            c.vert_offset_m[ch] = l.vert_offset_m as f32;
            c.horiz_offset_m[ch] = l.horiz_offset_m as f32;
            let (dx, dy) = l
                .two_point_m
                .unwrap_or((l.dist_correction_m, l.dist_correction_m));
            c.dist_correction_x_m[ch] = dx as f32;
            c.dist_correction_y_m[ch] = dy as f32;
            c.laser_id[ch] = laser_id as u8;
            c.ring[ch] = ring_of_laser.get(laser_id).copied().unwrap_or(0);
            max_rot_cdeg = max_rot_cdeg.max(c.rot_cdeg[ch].abs());
        }
        let channels = c;
        let mut offset_ns = [[0i64; CHANNELS]; BLOCKS];
        for (firing, row) in offset_ns.iter_mut().enumerate() {
            for (ch, o) in row.iter_mut().enumerate() {
                let us = model.block_duration_us() * firing as f64 + model.channel_offset_us(ch);
                *o = (us * 1000.0).round() as i64;
            }
        }
        Decoder {
            model,
            channels,
            row_elevation_deg,
            offset_ns,
            // Interpolation adds at most one (clamped) block step; 1 for rounding.
            max_point_shift_cdeg: max_rot_cdeg + MAX_BLOCK_STEP_CDEG as f32 + 1.0,
            distance_resolution_m: calibration.distance_resolution_m as f32,
            min_range_m: min_range_m as f32,
            max_range_m: max_range_m as f32,
            filter,
            trig: trig_table(),
            two_point: calibration.lasers.iter().any(|l| l.two_point_m.is_some()),
        }
    }

    /// Azimuth step (0.01°) from firing block `b` to the next firing, for each firing block.
    fn block_steps(p: &RawPacket, step: usize) -> [u16; BLOCKS] {
        let mut steps = [0u16; BLOCKS];
        let mut last = 0u16;
        for b in (0..BLOCKS).step_by(step) {
            let next = b + step;
            let s = if next < BLOCKS {
                let (a, n) = (p.azimuth_cdeg(b), p.azimuth_cdeg(next));
                // Both in [0, 36000): one wrap at most.
                if n >= a {
                    n - a
                } else {
                    n + (36000 - a)
                }
            } else {
                last
            };
            // A step that is no rotation is not trusted: keep the previous one.
            let s = if s > MAX_BLOCK_STEP_CDEG { last } else { s };
            steps[b] = s;
            last = s;
        }
        steps
    }

    /// Decode one packet, appending points in firing order to `out`, and calling `on_block`
    /// with the block of each point appended (the assembler needs it to split at the cut).
    pub(crate) fn decode(
        &self,
        p: &RawPacket,
        packet_stamp_ns: i64,
        out: &mut Vec<Point>,
        on_block: impl FnMut(u8),
    ) {
        // Two code paths, chosen once per packet: the rare two-point correction would
        // otherwise keep the common path from staying in registers.
        if self.two_point {
            self.decode_with::<true>(p, packet_stamp_ns, out, on_block)
        } else {
            self.decode_with::<false>(p, packet_stamp_ns, out, on_block)
        }
    }

    // Lane-indexed loops over several parallel per-channel arrays read better with an index.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn decode_with<const TWO_POINT: bool>(
        &self,
        p: &RawPacket,
        packet_stamp_ns: i64,
        out: &mut Vec<Point>,
        mut on_block: impl FnMut(u8),
    ) {
        let mode = p.return_mode();
        let step = if mode == ReturnMode::Dual { 2 } else { 1 };
        let steps = Self::block_steps(p, step);
        let single_flag = match mode {
            ReturnMode::Last => RETURN_LAST,
            _ => RETURN_STRONGEST,
        };
        out.reserve(BLOCKS * CHANNELS);
        // Far from the ends of i64, so adding a firing offset (< 2 ms) cannot overflow.
        let packet_stamp_ns = packet_stamp_ns.clamp(i64::MIN / 2, i64::MAX / 2);
        // Scratch for one firing, reused across its blocks (one clear per packet).
        let (mut l, mut l2) = (EMPTY_LANES, EMPTY_LANES);
        // Dual: one firing's points and the block each came from.
        let mut buf = [EMPTY_POINT; CHANNELS * 2];
        let mut from = [0u8; CHANNELS * 2];
        for b in (0..BLOCKS).step_by(step) {
            let az_cdeg = p.azimuth_cdeg(b);
            let step_cdeg = steps[b] as f32;
            let firing = b / step;
            let offsets = &self.offset_ns[firing];
            let mut n = 0usize;
            if step == 1 {
                self.lanes::<TWO_POINT>(p.block(b), az_cdeg, step_cdeg, &mut l);
                out.reserve(CHANNELS);
                let len = out.len();
                let spare = &mut out.spare_capacity_mut()[..CHANNELS];
                // Every lane is written, the count advances only past kept ones: no branch.
                for ch in 0..CHANNELS {
                    let point = self.point(&l, ch, packet_stamp_ns + offsets[ch], single_flag);
                    spare[n & (CHANNELS - 1)].write(point);
                    n += l.valid[ch] as usize;
                }
                // SAFETY: n ≤ CHANNELS, and the n slots after len were written above.
                unsafe { out.set_len(len + n) };
                for _ in 0..n {
                    on_block(b as u8);
                }
            } else {
                // Dual: the last-return block and its strongest-return partner.
                let (last_block, strongest_block) = (p.block(b), p.block((b + 1).min(BLOCKS - 1)));
                self.lanes::<TWO_POINT>(last_block, az_cdeg, step_cdeg, &mut l);
                self.lanes::<TWO_POINT>(strongest_block, az_cdeg, step_cdeg, &mut l2);
                let (last, strongest) = (&l, &l2);
                const BOTH: u8 = RETURN_LAST | RETURN_STRONGEST;
                for ch in 0..CHANNELS {
                    let (dl, ds) = (
                        distance_raw(last_block, ch),
                        distance_raw(strongest_block, ch),
                    );
                    let stamp_ns = packet_stamp_ns + offsets[ch];
                    // A firing's only valid return, or two identical ones, is one point flagged
                    // both (from the last-return block when it has it), as nebula does.
                    let (first, second) = if dl == ds || ds == 0 {
                        ((last, 0, BOTH), None)
                    } else if dl == 0 {
                        ((strongest, 1, BOTH), None)
                    } else {
                        (
                            (last, 0, RETURN_LAST),
                            Some((strongest, 1, RETURN_STRONGEST)),
                        )
                    };
                    for (lanes, k, flags) in std::iter::once(first).chain(second) {
                        if lanes.valid[ch] && self.keep(flags) {
                            buf[n] = self.point(lanes, ch, stamp_ns, flags);
                            from[n] = k;
                            n += 1;
                        }
                    }
                }
                out.extend_from_slice(&buf[..n]);
                for &k in &from[..n] {
                    on_block(b as u8 + k);
                }
            }
        }
    }

    #[inline]
    fn keep(&self, flags: u8) -> bool {
        match self.filter {
            ReturnFilter::All => true,
            ReturnFilter::Strongest => flags & RETURN_STRONGEST != 0,
            ReturnFilter::Last => flags & RETURN_LAST != 0,
        }
    }

    /// Calibrate one block's 32 channels fired at block azimuth `az_cdeg`, advancing
    /// `step_cdeg` per block, into `l`. Straight-line array code: every lane is computed,
    /// kept or not, and the loop vectorises.
    #[inline(always)]
    fn lanes<const TWO_POINT: bool>(
        &self,
        block: &[u8; BLOCK_LEN],
        az_cdeg: u16,
        step_cdeg: f32,
        l: &mut Lanes,
    ) {
        let c = &self.channels;
        let mut raw = [0u16; CHANNELS];
        for ch in 0..CHANNELS {
            raw[ch] = distance_raw(block, ch);
            l.intensity[ch] = block[4 + ch * 3 + 2];
        }
        let az_block = az_cdeg as f32;
        // cos and sin of block azimuth + interpolation − rot_correction by angle addition. The
        // block azimuth is a whole 0.01° step (exact from the table); the interpolation angle
        // is below 10° (larger steps are not trusted), where the series to the fifth power is
        // exact to 3e-8.
        let (cb, sb) = self.trig[(az_cdeg as usize).min(35999)];
        let mut cos_sin = [(0f32, 0f32); CHANNELS];
        for ch in 0..CHANNELS {
            let d = raw[ch] as f32 * self.distance_resolution_m + c.dist_correction_m[ch];
            l.valid[ch] = raw[ch] != 0 && d > self.min_range_m && d < self.max_range_m;
            // Interpolation inside the block, 0.01°.
            let e_cdeg = step_cdeg * c.frac[ch];
            // Azimuth exactly as the assembler and range image expect it: firing azimuth
            // interpolated inside the block, minus the laser's rot_correction, wrapped.
            let mut az = az_block + e_cdeg - c.rot_cdeg[ch];
            az = if az < 0.0 { az + 36000.0 } else { az };
            az = if az >= 36000.0 { az - 36000.0 } else { az };
            let e = e_cdeg * CDEG_TO_RAD;
            let e2 = e * e;
            let ce = 1.0 - e2 * (0.5 - e2 * (1.0 / 24.0));
            let se = e * (1.0 - e2 * ((1.0 / 6.0) - e2 * (1.0 / 120.0)));
            let (cr, sr) = (c.cos_rot[ch], c.sin_rot[ch]);
            let (c1, s1) = (cb * cr - sb * sr, sb * cr + cb * sr);
            let (cos, sin) = (c1 * ce - s1 * se, s1 * ce + c1 * se);
            cos_sin[ch] = (cos, sin);
            let xy = d * c.cos_vert[ch] - c.vert_offset_m[ch] * c.sin_vert[ch];
            l.x_m[ch] = xy * cos + c.horiz_offset_m[ch] * sin;
            l.y_m[ch] = -xy * sin + c.horiz_offset_m[ch] * cos;
            l.z_m[ch] = d * c.sin_vert[ch] + c.vert_offset_m[ch] * c.cos_vert[ch];
            l.range_m[ch] = d;
            l.azimuth_deg[ch] = az / 100.0;
        }
        if TWO_POINT {
            self.two_point_correction(l, &cos_sin);
        }
    }

    /// The ROS driver's two-point distance correction (HDL-64E manual): the distance used for
    /// each axis is corrected linearly in that axis' absolute coordinate, between 2.4 m (x in
    /// the ROS driver's frame, our −y) or 1.93 m (its y, our x) and 25.04 m; z uses the y
    /// (our x) distance, as the manual does. The range channel keeps the one-point distance.
    #[allow(clippy::needless_range_loop)]
    fn two_point_correction(&self, l: &mut Lanes, cos_sin: &[(f32, f32); CHANNELS]) {
        let c = &self.channels;
        for ch in 0..CHANNELS {
            let (cos, sin) = cos_sin[ch];
            let (d, dc) = (l.range_m[ch], c.dist_correction_m[ch]);
            let (dcx, dcy) = (c.dist_correction_x_m[ch], c.dist_correction_y_m[ch]);
            // |x| and |y| in the ROS driver's frame from the one-point distance.
            let (ros_x, ros_y) = (l.y_m[ch].abs(), l.x_m[ch].abs());
            let corr_x = (dc - dcx) * (ros_x - 2.4) / (25.04 - 2.4) + dcx - dc;
            let corr_y = (dc - dcy) * (ros_y - 1.93) / (25.04 - 1.93) + dcy - dc;
            let (cv, sv) = (c.cos_vert[ch], c.sin_vert[ch]);
            let (vo, ho) = (c.vert_offset_m[ch], c.horiz_offset_m[ch]);
            let xy_x = (d + corr_x) * cv - vo * sv;
            let xy_y = (d + corr_y) * cv - vo * sv;
            l.x_m[ch] = xy_y * cos + ho * sin;
            l.y_m[ch] = -xy_x * sin + ho * cos;
            l.z_m[ch] = (d + corr_y) * sv + vo * cv;
        }
    }

    #[inline(always)]
    fn point(&self, l: &Lanes, ch: usize, stamp_ns: i64, flags: u8) -> Point {
        Point {
            x_m: l.x_m[ch],
            y_m: l.y_m[ch],
            z_m: l.z_m[ch],
            range_m: l.range_m[ch],
            azimuth_deg: l.azimuth_deg[ch],
            stamp_ns,
            intensity: l.intensity[ch],
            laser_id: self.channels.laser_id[ch],
            ring: self.channels.ring[ch],
            returns: flags,
        }
    }
}

const EMPTY_LANES: Lanes = Lanes {
    x_m: [0.0; CHANNELS],
    y_m: [0.0; CHANNELS],
    z_m: [0.0; CHANNELS],
    range_m: [0.0; CHANNELS],
    azimuth_deg: [0.0; CHANNELS],
    intensity: [0; CHANNELS],
    valid: [false; CHANNELS],
};

const EMPTY_POINT: Point = Point {
    x_m: 0.0,
    y_m: 0.0,
    z_m: 0.0,
    range_m: 0.0,
    azimuth_deg: 0.0,
    stamp_ns: 0,
    intensity: 0,
    laser_id: 0,
    ring: 0,
    returns: 0,
};

/// Raw distance of channel `ch` (< 32) in one block's bytes; the index stays provably inside
/// the block, so no per-point bounds check.
#[inline(always)]
fn distance_raw(block: &[u8; BLOCK_LEN], ch: usize) -> u16 {
    let o = 4 + ch * 3;
    u16::from_le_bytes([block[o], block[o + 1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchor_uses_recorder_hour() {
        let hour = HOUR_NS;
        let rec = 10 * hour + 1_000_000_000; // 1 s past the hour
        assert_eq!(anchor_stamp_ns(rec, 999_000), 10 * hour + 999_000_000);
    }

    #[test]
    fn anchor_handles_hour_wrap_both_ways() {
        let hour = HOUR_NS;
        // Recorder just after the hour, sensor still in the previous hour.
        let rec = 10 * hour + 2_000_000; // 2 ms past
        let toh = 3_599_999_000u32; // 1 ms before the hour
        assert_eq!(anchor_stamp_ns(rec, toh), 10 * hour - 1_000_000);
        // Recorder just before the hour, sensor already past it.
        let rec = 10 * hour - 2_000_000;
        assert_eq!(anchor_stamp_ns(rec, 500), 10 * hour + 500_000);
    }

    #[test]
    fn anchor_never_overflows() {
        for rec in [i64::MIN, i64::MAX, 0, -1] {
            for toh in [0, 3_599_999_999] {
                let _ = anchor_stamp_ns(rec, toh);
            }
        }
    }
}
