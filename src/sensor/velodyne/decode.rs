//! One packet → points: per-channel firing time, azimuth interpolation inside a block,
//! calibration, range filter, return flags.

use super::raw::{RawPacket, BLOCKS, BLOCK_LEN, CHANNELS};
use super::scan::{Point, RETURN_LAST, RETURN_STRONGEST};
use super::{Calibration, Model, ReturnFilter, ReturnMode};

const HOUR_NS: i64 = 3_600_000_000_000;
const CDEG_TO_RAD: f32 = std::f32::consts::PI / 18000.0;
/// Block-to-block azimuth steps above this (0.01°) are not a rotation (corrupt or a jump):
/// the previous step is used instead. 10° per block would be > 15 000 RPM.
const MAX_BLOCK_STEP_CDEG: u16 = 1000;

/// Everything a channel's points need, indexed by channel: one table read per point.
#[derive(Debug, Clone, Copy, Default)]
struct Channel {
    /// Firing time inside the block / block duration.
    frac: f32,
    cos_vert: f32,
    sin_vert: f32,
    rot_cdeg: f32,
    dist_correction_m: f32,
    vert_offset_m: f32,
    horiz_offset_m: f32,
    laser_id: u8,
    ring: u8,
}

/// Precomputed tables for one model + calibration + range filter.
#[derive(Debug, Clone)]
pub(crate) struct Decoder {
    pub(crate) model: Model,
    channels: [Channel; CHANNELS],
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
    trig: Box<[(f32, f32); 36000]>,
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
        let mut channels = [Channel::default(); CHANNELS];
        let mut max_rot_cdeg = 0f32;
        for (ch, c) in channels.iter_mut().enumerate() {
            let laser_id = model.laser_of_channel(ch);
            let frac = (model.channel_offset_us(ch) / model.block_duration_us()) as f32;
            let Some(l) = calibration.lasers.get(laser_id) else {
                continue;
            };
            *c = Channel {
                frac,
                cos_vert: l.vert_correction_rad.cos() as f32,
                sin_vert: l.vert_correction_rad.sin() as f32,
                rot_cdeg: (l.rot_correction_rad.to_degrees() * 100.0) as f32,
                dist_correction_m: l.dist_correction_m as f32,
                vert_offset_m: l.vert_offset_m as f32,
                horiz_offset_m: l.horiz_offset_m as f32,
                laser_id: laser_id as u8,
                ring: ring_of_laser.get(laser_id).copied().unwrap_or(0),
            };
            max_rot_cdeg = max_rot_cdeg.max(c.rot_cdeg.abs());
        }
        let mut offset_ns = [[0i64; CHANNELS]; BLOCKS];
        for (firing, row) in offset_ns.iter_mut().enumerate() {
            for (ch, o) in row.iter_mut().enumerate() {
                let us = model.block_duration_us() * firing as f64 + model.channel_offset_us(ch);
                *o = (us * 1000.0).round() as i64;
            }
        }
        let mut trig = Box::new([(1f32, 0f32); 36000]);
        for (i, t) in trig.iter_mut().enumerate() {
            let a = (i as f64 / 100.0).to_radians();
            *t = (a.cos() as f32, a.sin() as f32);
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
            trig,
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
        for b in (0..BLOCKS).step_by(step) {
            let az_cdeg = p.azimuth_cdeg(b) as f32;
            let step_cdeg = steps[b] as f32;
            let firing = b / step;
            let offsets = &self.offset_ns[firing];
            // Dual: the last-return block and its strongest-return partner.
            let blocks = [p.block(b), p.block((b + 1).min(BLOCKS - 1))];
            for (ch, c) in self.channels.iter().enumerate() {
                let az = az_cdeg + step_cdeg * c.frac;
                let stamp_ns = packet_stamp_ns + offsets[ch];
                if step == 1 {
                    if self.push_point(blocks[0], ch, c, az, stamp_ns, single_flag, out) {
                        on_block(b as u8);
                    }
                } else {
                    let last = distance_raw(blocks[0], ch);
                    let strongest = distance_raw(blocks[1], ch);
                    const BOTH: u8 = RETURN_LAST | RETURN_STRONGEST;
                    // A firing's only valid return, or two identical ones, is one point flagged
                    // both (from the last-return block when it has it), as nebula does.
                    let (first, second) = if last == strongest || strongest == 0 {
                        ((0, BOTH), None)
                    } else if last == 0 {
                        ((1, BOTH), None)
                    } else {
                        ((0, RETURN_LAST), Some((1, RETURN_STRONGEST)))
                    };
                    for (k, flags) in std::iter::once(first).chain(second) {
                        if self.keep(flags)
                            && self.push_point(blocks[k], ch, c, az, stamp_ns, flags, out)
                        {
                            on_block((b + k) as u8);
                        }
                    }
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

    /// Appends the point when it has a return inside the range limits; true when it did.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn push_point(
        &self,
        block: &[u8; BLOCK_LEN],
        ch: usize,
        c: &Channel,
        firing_az_cdeg: f32,
        stamp_ns: i64,
        flags: u8,
        out: &mut Vec<Point>,
    ) -> bool {
        let raw = distance_raw(block, ch);
        if raw == 0 {
            return false;
        }
        let d = raw as f32 * self.distance_resolution_m + c.dist_correction_m;
        if !(d > self.min_range_m && d < self.max_range_m) {
            return false;
        }
        let mut az = firing_az_cdeg - c.rot_cdeg;
        if az < 0.0 {
            az += 36000.0;
        }
        if az >= 36000.0 {
            az -= 36000.0;
        }
        // Via u32: a float to 64-bit unsigned conversion is several instructions.
        let i = (az as u32).min(35999) as usize;
        let f = (az - i as f32) * CDEG_TO_RAD;
        let (c0, s0) = self.trig[i];
        // First-order step from the table entry: error below 1e-8.
        let cos = c0 - f * s0;
        let sin = s0 + f * c0;
        let xy = d * c.cos_vert - c.vert_offset_m * c.sin_vert;
        out.push(Point {
            x_m: xy * cos + c.horiz_offset_m * sin,
            y_m: -xy * sin + c.horiz_offset_m * cos,
            z_m: d * c.sin_vert + c.vert_offset_m * c.cos_vert,
            range_m: d,
            azimuth_deg: az / 100.0,
            stamp_ns,
            intensity: block[4 + ch * 3 + 2],
            laser_id: c.laser_id,
            ring: c.ring,
            returns: flags,
        });
        true
    }
}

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
