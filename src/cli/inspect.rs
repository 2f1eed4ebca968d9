use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::{Ctx, SensorArgs};
use crate::error::Outcome;
use crate::pipeline::{self, DecodeSummary, PipelineError};
use crate::recording::{self, Format, RecordingError, TopicInfo};

/// Example: `labeler inspect recordings/roundabout_seed7.mcap --json`
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Recording: ROS 2 bag (.mcap, .db3 or its folder with metadata.yaml), .pcap or .pcapng.
    pub file: PathBuf,
    /// Velodyne topic to decode when the bag holds several (default: the only one).
    #[arg(long)]
    pub topic: Option<String>,
    #[command(flatten)]
    pub sensor: SensorArgs,
}

#[derive(Debug, Serialize)]
struct TopicOut {
    name: String,
    msg_type: String,
    count: u64,
    first_ns: Option<i64>,
    last_ns: Option<i64>,
    /// Messages per second over the topic's span.
    rate_hz: Option<f64>,
}

#[derive(Debug, Serialize)]
struct PositionOut {
    packets: u64,
    first_nmea: Option<String>,
    errors: u64,
}

#[derive(Debug, Serialize)]
struct InspectOut {
    file: String,
    format: String,
    start_ns: Option<i64>,
    end_ns: Option<i64>,
    duration_s: Option<f64>,
    topics: Vec<TopicOut>,
    /// Decoded Velodyne stream; null when the recording holds none.
    velodyne: Option<DecodeSummary>,
    /// Why `velodyne` is null.
    velodyne_note: Option<String>,
    /// Velodyne position packets (pcap only).
    position: Option<PositionOut>,
}

pub fn run(args: InspectArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let decode_config = args.sensor.apply(&ctx.config.decode)?;
    let rec = recording::open_with(&args.file, &ctx.config.recording)
        .with_context(|| format!("cannot open {}", args.file.display()))?;
    let topics = rec.topics()?;
    let span = recording::Recording::time_span_ns(&topics);

    let bar = super::progress_bar(None, "rotations", ctx);
    let mut on_scan = |_scan: crate::sensor::velodyne::Scan| {
        bar.inc(1);
        Ok(())
    };
    let (velodyne, velodyne_note) =
        match pipeline::decode_opened(&rec, args.topic.as_deref(), &decode_config, &mut on_scan) {
            Ok(summary) => (Some(summary), None),
            // A recording without Velodyne data is worth inspecting all the same.
            Err(PipelineError::Recording(e @ RecordingError::NoLidarTopic { .. })) => {
                (None, Some(e.to_string()))
            }
            Err(PipelineError::NoPackets { .. }) if args.topic.is_none() => {
                (None, Some("no decodable Velodyne data packet".to_string()))
            }
            Err(e) => return Err(e.into()),
        };
    bar.finish_and_clear();

    let position = if matches!(rec.format(), Format::Pcap | Format::PcapNg) {
        let mut stream = rec.position_packets()?;
        let mut first = None;
        let mut packets = 0;
        for p in stream.by_ref().flatten() {
            packets += 1;
            if first.is_none() {
                first = Some(p.nmea);
            }
        }
        Some(PositionOut {
            packets,
            first_nmea: first,
            errors: stream.stats().errors,
        })
    } else {
        None
    };

    let out = InspectOut {
        file: args.file.display().to_string(),
        format: rec.format().to_string(),
        start_ns: span.map(|s| s.0),
        end_ns: span.map(|s| s.1),
        duration_s: span.map(|(a, b)| (b - a) as f64 * 1e-9),
        topics: topics.iter().map(topic_out).collect(),
        velodyne,
        velodyne_note,
        position,
    };
    let lost = out.velodyne.as_ref().map_or(0, DecodeSummary::lost);
    if ctx.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&out);
    }
    Ok(Outcome::from_lost(lost))
}

fn topic_out(t: &TopicInfo) -> TopicOut {
    let rate_hz = match (t.first_ns, t.last_ns) {
        (Some(a), Some(b)) if b > a && t.count > 1 => {
            Some((t.count - 1) as f64 / ((b - a) as f64 * 1e-9))
        }
        _ => None,
    };
    TopicOut {
        name: t.name.clone(),
        msg_type: t.msg_type.clone(),
        count: t.count,
        first_ns: t.first_ns,
        last_ns: t.last_ns,
        rate_hz,
    }
}

fn print_text(out: &InspectOut) {
    println!("file      {}", out.file);
    println!("format    {}", out.format);
    if let Some(d) = out.duration_s {
        println!("duration  {d:.3} s");
    }
    println!();
    println!(
        "{:<32} {:<40} {:>8} {:>9}",
        "topic", "type", "count", "rate Hz"
    );
    for t in &out.topics {
        let rate = t.rate_hz.map_or("-".to_string(), |r| format!("{r:.2}"));
        println!(
            "{:<32} {:<40} {:>8} {:>9}",
            t.name, t.msg_type, t.count, rate
        );
    }
    println!();
    match &out.velodyne {
        Some(v) => {
            println!("velodyne topic        {}", v.topic);
            println!("sensor model          {}", v.model);
            println!("return mode           {}", v.return_mode);
            println!("calibration           {}", v.calibration);
            println!(
                "rpm                   {}",
                v.rpm.map_or("-".to_string(), |r| format!("{r:.1}"))
            );
            println!(
                "packets per rotation  {}",
                v.packets_per_rotation
                    .map_or("-".to_string(), |p| format!("{p:.1}"))
            );
            println!("packets               {}", v.packets);
            println!(
                "rotations             {} ({} complete, {} partial)",
                v.rotations, v.complete_rotations, v.partial_rotations
            );
            println!("points                {}", v.points);
            println!(
                "clock                 {} (offset {:.3} s, {} changes)",
                v.clock,
                v.clock_offset_ns as f64 * 1e-9,
                v.clock_changes
            );
            println!(
                "dropped packets       {} (in {} gaps)",
                v.dropped_packets, v.gaps
            );
            println!("duplicate packets     {}", v.duplicate_packets);
            println!("out-of-order packets  {}", v.out_of_order_packets);
            println!("corrupt packets       {}", v.corrupt_packets);
            println!("unreadable messages   {}", v.bad_messages);
            for s in &v.skips {
                let at = s
                    .msg_index
                    .map_or(String::new(), |i| format!("message {i}: "));
                println!("  skipped {at}{}", s.reason);
            }
        }
        None => println!(
            "velodyne              none ({})",
            out.velodyne_note.as_deref().unwrap_or("")
        ),
    }
    if let Some(p) = &out.position {
        println!("position packets      {}", p.packets);
        if let Some(n) = &p.first_nmea {
            println!("first NMEA            {n}");
        }
    }
}
