//! Packets → rotations. A rotation ends where the points' azimuth passes the cut azimuth; the
//! split is per point (a laser whose corrected azimuth has passed the cut goes to the next
//! scan even when its block has not), as nebula does.

use super::decode::{anchor_stamp_ns, Decoder};
use super::point::Point;
use super::raw::{RawPacket, BLOCKS, HOUR_US};
use super::{Calibration, DecodeConfig, Model, ReturnMode, VelodyneError};

/// One rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// 0-based, in emission order.
    pub index: u64,
    /// Earliest and latest firing time in the scan, ns since the Unix epoch.
    pub start_ns: i64,
    pub end_ns: i64,
    pub model: Model,
    /// Return mode of the scan's first packet.
    pub return_mode: ReturnMode,
    /// Both ends of the rotation were seen crossing the cut. False for the first and last
    /// rotation of a stream and around a long interruption.
    pub complete: bool,
    /// Packets estimated lost inside this scan (from gaps in the sensor clock).
    pub dropped_packets: u64,
    /// Packets whose first block falls in this scan.
    pub packets: u32,
    /// Rotation rate measured over this scan's packets; None with fewer than two packets.
    pub rpm: Option<f32>,
    /// Cut azimuth the scan was split at, degrees.
    pub cut_azimuth_deg: f64,
    /// Elevation of each range-image row, degrees, row 0 highest.
    pub row_elevation_deg: Vec<f32>,
    /// Clock the stamps of the scan's first packet were put on.
    pub clock: ClockSource,
    /// Points in firing order; empty when [`SkipPoints`] left them undecoded.
    pub points: Vec<Point>,
    /// The rotation's points were not decoded ([`ScanAssembler::skip_points`]): `points` is
    /// empty and `end_ns` is its last packet's stamp; every other field is as decoded.
    pub points_skipped: bool,
}

/// Rotations whose points the caller will not use, left undecoded: a caller that refuses a
/// rotation on its start time or completeness alone (the labeller's selection) saves the
/// decoding. The rotation's start, completeness, packets, drops and rate stay exact.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SkipPoints {
    /// Every rotation (only times and completeness are wanted).
    pub all: bool,
    /// Rotations not started by a crossing of the cut (they are never complete).
    pub incomplete: bool,
    /// Sorted, disjoint `[from, to]` stamp spans, ns: a rotation whose first packet is stamped
    /// `t` is skipped when `[t, t + SKIP_SPAN_MARGIN_NS]` lies inside one. Shared, since every
    /// assembler of a stream gets a copy.
    pub spans_ns: std::sync::Arc<[(i64, i64)]>,
}

/// A rotation starts at most one packet (under 1.4 ms on every supported model) after the
/// stamp of the packet that opens it; ten times that is the margin [`SkipPoints::spans_ns`]
/// must hold beyond it.
pub const SKIP_SPAN_MARGIN_NS: i64 = 10_000_000;

impl SkipPoints {
    /// Whether a rotation opened by a packet stamped `stamp_ns` is skipped.
    fn skips(&self, stamp_ns: i64, started_by_crossing: bool) -> bool {
        if self.all || (self.incomplete && !started_by_crossing) {
            return true;
        }
        let i = self.spans_ns.partition_point(|s| s.1 < stamp_ns);
        self.spans_ns.get(i).is_some_and(|&(a, b)| {
            a <= stamp_ns && stamp_ns.saturating_add(SKIP_SPAN_MARGIN_NS) <= b
        })
    }
}

/// Which clock point stamps are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClockSource {
    /// The sensor clock (GPS/PTP synchronised): recorder hour + the packet's µs past the hour
    /// lies within `clock_tolerance_s` of the recorder stamp.
    #[default]
    Sensor,
    /// Unsynchronised sensor clock: sensor time (only relative timing trusted) + `offset_ns`,
    /// one offset (recorder stamp − sensor time of the first packet) per stretch of stream.
    RecorderAligned { offset_ns: i64 },
}

impl ClockSource {
    /// Offset added to sensor time, ns (0 for the synchronised sensor clock).
    pub fn offset_ns(self) -> i64 {
        match self {
            ClockSource::Sensor => 0,
            ClockSource::RecorderAligned { offset_ns } => offset_ns,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            ClockSource::Sensor => "sensor (synchronised)",
            ClockSource::RecorderAligned { .. } => "recorder-aligned",
        }
    }
}

/// Running totals since the assembler was built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Packets accepted and decoded.
    pub packets: u64,
    /// Packets rejected with an error (layout, model mismatch).
    pub corrupt: u64,
    /// Packets identical in stamp and azimuth to one of the last 16 accepted, skipped.
    pub duplicates: u64,
    /// Packets whose sensor stamp is before the previous accepted one, skipped.
    pub out_of_order: u64,
    /// Gaps in the sensor clock longer than 1.5 packet periods.
    pub gaps: u64,
    /// Packets estimated lost in those gaps.
    pub dropped_packets: u64,
    /// Points that arrived for a scan already emitted (dropped).
    pub late_points: u64,
    /// Scans emitted.
    pub scans: u64,
    /// Times the clock was re-chosen after the first packet (sensor stamps left the
    /// tolerance around the recorder's: a jump, a lost or regained synchronisation).
    pub clock_changes: u64,
}

struct Builder {
    rotation: i64,
    clock: ClockSource,
    started_by_crossing: bool,
    return_mode: ReturnMode,
    points: Vec<Point>,
    start_ns: i64,
    end_ns: i64,
    packets: u32,
    dropped: u64,
    sweep_cdeg: f64,
    sweep_ns: i64,
    /// Points not decoded (see [`SkipPoints`]); stamps still bound the rotation.
    skip: bool,
}

impl Builder {
    fn touch(&mut self, stamp_ns: i64) {
        self.start_ns = self.start_ns.min(stamp_ns);
        self.end_ns = self.end_ns.max(stamp_ns);
    }
}

#[derive(Clone, Copy)]
struct Prev {
    toh_us: u32,
    base_ns: i64,
    first_az_cdeg: u16,
    rotation: i64,
    phase_cdeg: f32,
}

/// Streams packets into scans. Build one per sensor stream.
pub struct ScanAssembler {
    decoder: Decoder,
    model_override: bool,
    cut_deg: f64,
    cut_cdeg: f32,
    counters: Counters,
    open: Vec<Builder>,
    next_index: u64,
    prev: Option<Prev>,
    /// First rotation number of the current uninterrupted segment.
    segment_first: i64,
    emitted_through: i64,
    recent: [(u32, u16); 16],
    recent_len: usize,
    recent_pos: usize,
    period_ns: Option<i64>,
    pts: Vec<Point>,
    blks: Vec<u8>,
    clock_tolerance_ns: i64,
    /// None until the first accepted packet.
    clock: Option<ClockSource>,
    /// Capacity for a new scan's points: the size of the last one decoded, and some.
    points_hint: usize,
    skip: SkipPoints,
}

/// A difference of two azimuths in [0, 36000) wrapped into (-18000, 18000]. Branches, not
/// `%`: this runs per point and fmod is a library call.
#[inline]
fn wrap_signed_cdeg(mut d: f32) -> f32 {
    if d > 18000.0 {
        d -= 36000.0;
    } else if d <= -18000.0 {
        d += 36000.0;
    }
    d
}

#[inline]
fn wrap_cdeg(a: f32) -> f32 {
    let a = a % 36000.0;
    if a < 0.0 {
        a + 36000.0
    } else {
        a
    }
}

impl ScanAssembler {
    /// `model` is the stream's model (the override, or the first packet's product id, see
    /// [`super::resolve_model`]); `model_override` says whether packets' product ids are to be
    /// ignored. `config` must have passed `validate()`.
    pub fn new(
        config: &DecodeConfig,
        model: Model,
        model_override: bool,
        calibration: &Calibration,
    ) -> Result<ScanAssembler, VelodyneError> {
        calibration.check_model(model)?;
        let decoder = Decoder::new(
            model,
            calibration,
            config.min_range_m,
            config.max_range_m,
            config.returns,
        );
        Ok(ScanAssembler {
            decoder,
            model_override,
            cut_deg: config.cut_azimuth_deg,
            cut_cdeg: (config.cut_azimuth_deg * 100.0) as f32,
            counters: Counters::default(),
            open: Vec::new(),
            next_index: 0,
            prev: None,
            segment_first: 0,
            emitted_through: i64::MIN,
            recent: [(0, 0); 16],
            recent_len: 0,
            recent_pos: 0,
            period_ns: None,
            pts: Vec::with_capacity(BLOCKS * 32),
            blks: Vec::with_capacity(BLOCKS * 32),
            clock_tolerance_ns: (config.clock_tolerance_s * 1e9) as i64,
            clock: None,
            points_hint: 0,
            skip: SkipPoints::default(),
        })
    }

    /// Leave the points of the rotations `skip` names undecoded from now on.
    pub fn skip_points(&mut self, skip: SkipPoints) {
        self.skip = skip;
    }

    /// Capacity a new scan's points start with (the last decoded scan's size and an eighth).
    pub fn points_hint(&self) -> usize {
        self.points_hint
    }

    /// Start new scans with room for `n` points: an assembler that follows another on the
    /// same stream then grows no buffer.
    pub fn set_points_hint(&mut self, n: usize) {
        self.points_hint = n;
    }

    pub fn model(&self) -> Model {
        self.decoder.model
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The clock of the latest accepted packet; None before the first.
    pub fn clock(&self) -> Option<ClockSource> {
        self.clock
    }

    /// Packet stamp on the chosen clock. The current clock is kept while it stays within the
    /// tolerance of the recorder stamp (so relative times stay exact); otherwise it is chosen
    /// again from this packet: the sensor clock when that is within tolerance, else a new
    /// offset onto the recorder clock.
    fn packet_stamp_ns(&mut self, recorder_stamp_ns: i64, toh_us: u32) -> i64 {
        let tol = self.clock_tolerance_ns.unsigned_abs();
        if let Some(clock) = self.clock {
            let offset = clock.offset_ns();
            // The hour comes from the recorder stamp moved onto the sensor clock.
            let t = anchor_stamp_ns(recorder_stamp_ns.saturating_sub(offset), toh_us)
                .saturating_add(offset);
            if t.abs_diff(recorder_stamp_ns) <= tol {
                return t;
            }
            self.counters.clock_changes += 1;
        }
        let sensor = anchor_stamp_ns(recorder_stamp_ns, toh_us);
        if sensor.abs_diff(recorder_stamp_ns) <= tol {
            self.clock = Some(ClockSource::Sensor);
            sensor
        } else {
            self.clock = Some(ClockSource::RecorderAligned {
                offset_ns: recorder_stamp_ns.saturating_sub(sensor),
            });
            recorder_stamp_ns
        }
    }

    /// Elevation of each range-image row, degrees, row 0 highest.
    pub fn row_elevation_deg(&self) -> &[f32] {
        &self.decoder.row_elevation_deg
    }

    /// Feed one packet with the recorder's stamp (ns since the epoch). Returns the scans this
    /// packet completed (usually none or one). `Err` = the packet was rejected and counted in
    /// `corrupt`; duplicates and out-of-order packets are counted and skipped with `Ok`.
    pub fn push(
        &mut self,
        recorder_stamp_ns: i64,
        bytes: &[u8],
    ) -> Result<Vec<Scan>, VelodyneError> {
        let p = match RawPacket::parse(bytes) {
            Ok(p) => p,
            Err(e) => {
                self.counters.corrupt += 1;
                return Err(e.into());
            }
        };
        let model = self.decoder.model;
        if !self.model_override && p.product_id() != model.product_id() {
            self.counters.corrupt += 1;
            let found_model = Model::from_product_id(p.product_id())
                .map(Model::as_str)
                .unwrap_or("unknown");
            return Err(VelodyneError::ModelMismatch {
                expected: model,
                found: p.product_id(),
                found_model,
            });
        }
        let toh = p.stamp_toh_us();
        let first_az = p.azimuth_cdeg(0);
        let mode = p.return_mode();
        let mut emitted = Vec::new();

        let mut dropped_here = 0u64;
        // Azimuth swept since the previous packet and its stamp, for the rate estimate.
        let mut sweep_from: Option<(f64, i64)> = None;
        if let Some(prev) = self.prev {
            if self.recent[..self.recent_len].contains(&(toh, first_az)) {
                self.counters.duplicates += 1;
                return Ok(emitted);
            }
            let mut dt_us = (toh as i64 - prev.toh_us as i64).rem_euclid(HOUR_US as i64);
            if dt_us > HOUR_US as i64 / 2 {
                dt_us -= HOUR_US as i64;
            }
            if dt_us <= 0 {
                self.counters.out_of_order += 1;
                return Ok(emitted);
            }
            let firings = if mode == ReturnMode::Dual { 6 } else { 12 };
            let period_us = model.block_duration_us() * firings as f64;
            let dt = dt_us as f64;
            if dt > 1.5 * period_us {
                dropped_here = ((dt / period_us).round() as u64).saturating_sub(1);
                self.counters.gaps += 1;
                self.counters.dropped_packets += dropped_here;
                // A long interruption: the rotations around it cannot be complete.
                let half_rotation_ns = self.period_ns.unwrap_or(200_000_000) / 2;
                if dt_us.saturating_mul(1000) >= half_rotation_ns {
                    for b in std::mem::take(&mut self.open) {
                        emitted.push(self.emit(b, false));
                    }
                    self.prev = None;
                }
            } else {
                let daz = (36000 + first_az as i64 - prev.first_az_cdeg as i64) % 36000;
                sweep_from = Some((daz as f64, prev.base_ns));
            }
        }
        let changes = self.counters.clock_changes;
        let base_ns = self.packet_stamp_ns(recorder_stamp_ns, toh);
        let clock = self.clock.unwrap_or_default();
        // Across a clock change the stamp difference is not the sensor's: no rate sample.
        let sweep = sweep_from
            .filter(|_| self.counters.clock_changes == changes)
            .map(|(daz, prev_ns)| (daz, base_ns.saturating_sub(prev_ns)));
        self.recent[self.recent_pos] = (toh, first_az);
        self.recent_pos = (self.recent_pos + 1) % self.recent.len();
        self.recent_len = (self.recent_len + 1).min(self.recent.len());
        self.counters.packets += 1;

        // Rotation number and phase past the cut of each firing block.
        let step = if mode == ReturnMode::Dual { 2 } else { 1 };
        let mut rot = [0i64; BLOCKS];
        let mut phase = [0f32; BLOCKS];
        let (mut r, mut last_phase) = match self.prev {
            Some(prev) => (prev.rotation, prev.phase_cdeg),
            None => {
                let r = self.emitted_through.saturating_add(2).max(0);
                self.segment_first = r;
                (r, -1.0)
            }
        };
        // No point of a block whose phase is this far from the cut can cross it.
        let margin = self.decoder.max_point_shift_cdeg;
        let mut near_cut = false;
        for b in (0..BLOCKS).step_by(step) {
            let ph = wrap_cdeg(p.azimuth_cdeg(b) as f32 - self.cut_cdeg);
            if last_phase >= 0.0 && ph < last_phase - 18000.0 {
                r += 1;
            }
            near_cut |= ph < margin || ph > 36000.0 - margin;
            last_phase = ph;
            for k in 0..step {
                rot[b + k] = r;
                phase[b + k] = ph;
            }
        }
        let rot0 = rot[0];
        {
            let b0 = self.builder(rot0, mode, clock, base_ns);
            b0.packets += 1;
            b0.dropped += dropped_here;
            b0.touch(base_ns);
            if let Some((daz, dns)) = sweep {
                b0.sweep_cdeg += daz;
                b0.sweep_ns += dns;
            }
        }

        if !near_cut && r == rot0 && rot0 > self.emitted_through {
            // The whole packet is one rotation: decode straight into its scan.
            let decoder = &self.decoder;
            let pos = self
                .open
                .binary_search_by_key(&rot0, |b| b.rotation)
                .unwrap_or_else(|i| i);
            if let Some(bl) = self.open.get_mut(pos).filter(|bl| !bl.skip) {
                let n0 = bl.points.len();
                decoder.decode(&p, base_ns, &mut bl.points, |_| {});
                // Stamps grow in firing order: the first and last point bound them.
                if let (Some(first), Some(last)) = (bl.points.get(n0), bl.points.last()) {
                    let (t0, t1) = (first.stamp_ns, last.stamp_ns);
                    bl.touch(t0);
                    bl.touch(t1);
                }
            }
        } else {
            self.pts.clear();
            self.blks.clear();
            let (mut pts, mut blks) = (
                std::mem::take(&mut self.pts),
                std::mem::take(&mut self.blks),
            );
            self.decoder.decode(&p, base_ns, &mut pts, |b| blks.push(b));
            for (pt, &b) in pts.iter().zip(blks.iter()) {
                let b = b as usize;
                let delta = wrap_signed_cdeg(pt.azimuth_deg * 100.0 - p.azimuth_cdeg(b) as f32);
                let unwrapped = phase[b] + delta;
                let r = if unwrapped >= 36000.0 {
                    rot[b] + 1
                } else if unwrapped < 0.0 {
                    rot[b] - 1
                } else {
                    rot[b]
                };
                if r <= self.emitted_through {
                    self.counters.late_points += 1;
                    continue;
                }
                let bl = self.builder(r, mode, clock, base_ns);
                // A skipped rotation is still touched: its start stays the decoded one's.
                bl.touch(pt.stamp_ns);
                if !bl.skip {
                    bl.points.push(*pt);
                }
            }
            self.pts = pts;
            self.blks = blks;
        }

        // Emit rotations that can get no more points: corrections are far below 90°.
        let (r_cur, ph_cur) = (r, last_phase);
        while let Some(first) = self.open.first() {
            let done =
                first.rotation < r_cur - 1 || (first.rotation == r_cur - 1 && ph_cur >= 9000.0);
            if !done {
                break;
            }
            let b = self.open.remove(0);
            emitted.push(self.emit(b, true));
        }
        self.prev = Some(Prev {
            toh_us: toh,
            base_ns,
            first_az_cdeg: first_az,
            rotation: r_cur,
            phase_cdeg: ph_cur,
        });
        Ok(emitted)
    }

    /// End of stream: the rotations still open. All but the newest have seen the cut pass
    /// (a later rotation got points), so only the newest is flagged partial.
    pub fn finish(&mut self) -> Vec<Scan> {
        let open = std::mem::take(&mut self.open);
        self.prev = None;
        let n = open.len();
        open.into_iter()
            .enumerate()
            .map(|(i, b)| self.emit(b, i + 1 < n))
            .collect()
    }

    /// The open rotation `rotation`, opened by the packet stamped `stamp_ns` when new.
    fn builder(
        &mut self,
        rotation: i64,
        mode: ReturnMode,
        clock: ClockSource,
        stamp_ns: i64,
    ) -> &mut Builder {
        let pos = match self.open.binary_search_by_key(&rotation, |b| b.rotation) {
            Ok(i) => i,
            Err(i) => {
                let started_by_crossing = rotation > self.segment_first;
                let skip = self.skip.skips(stamp_ns, started_by_crossing);
                self.open.insert(
                    i,
                    Builder {
                        rotation,
                        clock,
                        started_by_crossing,
                        return_mode: mode,
                        points: if skip {
                            Vec::new()
                        } else {
                            Vec::with_capacity(self.points_hint)
                        },
                        start_ns: i64::MAX,
                        end_ns: i64::MIN,
                        packets: 0,
                        dropped: 0,
                        sweep_cdeg: 0.0,
                        sweep_ns: 0,
                        skip,
                    },
                );
                i
            }
        };
        &mut self.open[pos]
    }

    fn emit(&mut self, b: Builder, ended_by_crossing: bool) -> Scan {
        self.emitted_through = self.emitted_through.max(b.rotation);
        let rpm = (b.sweep_ns > 0 && b.sweep_cdeg > 0.0)
            .then(|| (b.sweep_cdeg / 36000.0 / (b.sweep_ns as f64 * 1e-9) * 60.0) as f32);
        if let Some(rpm) = rpm {
            if rpm > 1.0 {
                self.period_ns = Some((60e9 / rpm as f64) as i64);
            }
        }
        let (start_ns, end_ns) = if b.start_ns <= b.end_ns {
            (b.start_ns, b.end_ns)
        } else {
            (0, 0)
        };
        if !b.skip {
            self.points_hint = b.points.len() + b.points.len() / 8;
        }
        let index = self.next_index;
        self.next_index += 1;
        self.counters.scans += 1;
        Scan {
            index,
            start_ns,
            end_ns,
            model: self.decoder.model,
            return_mode: b.return_mode,
            complete: b.started_by_crossing && ended_by_crossing,
            dropped_packets: b.dropped,
            packets: b.packets,
            rpm,
            cut_azimuth_deg: self.cut_deg,
            row_elevation_deg: self.decoder.row_elevation_deg.clone(),
            clock: b.clock,
            points: b.points,
            points_skipped: b.skip,
        }
    }
}
