//! Which rotations of a drive get labelled, in one place: the every-N-metres rule and the
//! variance gate ([`Selector`]), the odometer they read, the stamp spans where no pose can
//! pass the gate, the never-due test that lets the decoder leave MCAP chunks compressed, the
//! rotations whose points are never decoded, and the decision for each decoded rotation.

use std::cell::RefCell;

use crate::config::Config;
use crate::label::select::{Candidate, Odometer, Selector, SkipCounts, SkipReason};
use crate::motion::{Compensation, Trajectory};
use crate::recording::Recording;
use crate::sensor::velodyne::{DecodeConfig, Scan, SkipPoints};

use super::decode::{decode_selected, PipelineError, SelectedSummary};
use super::label::{speed_measured, ScanMotion};
use super::window::Window;

/// The selection over one drive. Interior mutability: the decoder asks `due` while the
/// rotations it hands back are taken.
pub struct SelectionPlan<'d> {
    selector: RefCell<Selector>,
    odometer: Odometer,
    trajectory: &'d Trajectory,
    compensation: Compensation,
    skip_chunks: bool,
    skip_points: SkipPoints,
    /// [min east, min north, max east, max north] of the road map, m.
    extent_m: [f64; 4],
    /// Label only rotations starting in this window (a sharded run's unit).
    window: Option<Window>,
}

/// How long after a window's end decoding goes on, so that the rotations starting inside it
/// are assembled whole (a rotation lasts 0.1 s at 10 Hz, 0.2 s at the slowest 5 Hz).
const WINDOW_TAIL_NS: i64 = 1_000_000_000;

/// What happens to one decoded rotation.
#[derive(Debug, Clone, Copy)]
pub enum Decision {
    /// Label it with this motion.
    Label(ScanMotion),
    /// Not labelled, for this reason.
    Skip(SkipReason),
}

/// What a selected decode saw and decided.
#[derive(Debug, Clone, Default)]
pub struct SelectionOutcome {
    pub decoded: SelectedSummary,
    /// Rotations handed back by the decoder.
    pub candidates: u64,
    /// Rotations not labelled, by reason.
    pub skips: SkipCounts,
    /// Rotations labelled (handed to the caller).
    pub labelled: u64,
}

impl<'d> SelectionPlan<'d> {
    /// The plan for a drive with this `track` (see [`super::Drive::track`]), trajectory and
    /// road extent.
    pub fn new(
        cfg: &Config,
        track: &[(i64, f64, f64)],
        trajectory: &'d Trajectory,
        extent_m: [f64; 4],
    ) -> SelectionPlan<'d> {
        SelectionPlan {
            selector: RefCell::new(Selector::new(&cfg.select)),
            odometer: Odometer::new(track),
            trajectory,
            compensation: cfg.motion.compensation,
            skip_chunks: cfg.select.skip_chunks,
            // `take` refuses a rotation on its start and completeness alone in these cases, so
            // their points are not decoded (the skip counts stay those of decoded rotations).
            skip_points: SkipPoints {
                all: false,
                incomplete: true,
                spans_ns: trajectory
                    .spans_refused_ns(cfg.select.max_variance_m2)
                    .into(),
            },
            extent_m,
            window: None,
        }
    }

    /// Label only the rotations starting in `window`; decoding stops after it. The rotations
    /// before it are decoded and decided as in a whole run (the walk has to reach the window
    /// in the same state), so its rotations get the numbers a whole run gives them.
    pub fn with_window(mut self, window: Option<Window>) -> SelectionPlan<'d> {
        self.window = window;
        self
    }

    /// No packet after this stamp is needed.
    fn stop_ns(&self) -> i64 {
        self.window
            .map_or(i64::MAX, |w| w.to_ns.saturating_add(WINDOW_TAIL_NS))
    }

    fn in_window(&self, t_ns: i64) -> bool {
        self.window.is_none_or(|w| w.contains(t_ns))
    }

    pub fn odometer(&self) -> &Odometer {
        &self.odometer
    }

    /// Whether a packet stamped `t_ns` may belong to a rotation that is due.
    pub fn due(&self, t_ns: i64) -> bool {
        t_ns <= self.stop_ns() && self.selector.borrow().due(self.odometer.at(t_ns))
    }

    /// Whether no packet stamped within [a, b] can be due given what was taken so far.
    /// `due` is monotone in time between takes (the odometer never decreases), so a span whose
    /// end is not due and that lies inside the track holds no due packet.
    pub fn never_due(&self, a_ns: i64, b_ns: i64) -> bool {
        if a_ns > self.stop_ns() {
            return true;
        }
        self.skip_chunks
            && self.odometer.at(a_ns).is_some()
            && self
                .odometer
                .at(b_ns)
                .is_some_and(|d| !self.selector.borrow().due(Some(d)))
    }

    /// The rotations whose points need not be decoded.
    pub fn skip_points(&self) -> &SkipPoints {
        &self.skip_points
    }

    /// Take or refuse one decoded rotation.
    pub fn decide(&self, scan: &Scan) -> Decision {
        let base = self.trajectory.pose_at(scan.start_ns);
        let cand = Candidate {
            complete: scan.complete,
            pose: base.as_ref().and_then(|b| {
                self.odometer
                    .at(scan.start_ns)
                    .map(|d| (d, b.sigma_e_m.powi(2), b.sigma_n_m.powi(2)))
            }),
        };
        let taken = self.selector.borrow_mut().take(&cand);
        match (taken, base) {
            (Ok(()), Some(b)) => {
                let e = self.extent_m;
                let inside =
                    b.east_m >= e[0] && b.east_m <= e[2] && b.north_m >= e[1] && b.north_m <= e[3];
                let speed_missing = self.trajectory.has_speeds()
                    && !speed_measured(
                        self.trajectory,
                        self.compensation,
                        scan.start_ns,
                        scan.end_ns,
                    );
                if !inside {
                    Decision::Skip(SkipReason::OutsideMap)
                } else if speed_missing {
                    // Compensating with speed 0 would smear the scan: no label beats a wrong one.
                    Decision::Skip(SkipReason::NoSpeed)
                } else {
                    Decision::Label(ScanMotion::at_scan(
                        self.trajectory,
                        self.compensation,
                        b,
                        scan.start_ns,
                        scan.end_ns,
                    ))
                }
            }
            (Ok(()), None) => Decision::Skip(SkipReason::NoPose),
            (Err(r), _) => Decision::Skip(r),
        }
    }

    /// Decode `rec` under this plan; every rotation to label goes to `on_label` with its
    /// number (0, 1, … in stamp order over the whole recording) and motion. With a window,
    /// only the rotations starting in it are handed on and counted.
    pub fn decode(
        &self,
        rec: &Recording,
        decode: &DecodeConfig,
        on_label: &mut dyn FnMut(u64, Scan, ScanMotion) -> Result<(), String>,
    ) -> Result<SelectionOutcome, PipelineError> {
        let mut out = SelectionOutcome::default();
        let mut numbered = 0u64;
        let mut due = |t_ns: i64| self.due(t_ns);
        let never_due = |a_ns: i64, b_ns: i64| self.never_due(a_ns, b_ns);
        let decoded = decode_selected(
            rec,
            None,
            decode,
            &mut due,
            Some(&never_due),
            &self.skip_points,
            &mut |scan: Scan| {
                let mine = self.in_window(scan.start_ns);
                out.candidates += mine as u64;
                match self.decide(&scan) {
                    Decision::Label(motion) => {
                        let k = numbered;
                        numbered += 1;
                        if !mine {
                            return Ok(());
                        }
                        out.labelled += 1;
                        on_label(k, scan, motion)
                    }
                    Decision::Skip(reason) => {
                        if mine {
                            *out.skips.entry(reason).or_default() += 1;
                        }
                        Ok(())
                    }
                }
            },
        )?;
        out.decoded = decoded;
        Ok(out)
    }
}
