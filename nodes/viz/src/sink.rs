//! Where the records go: a Rerun recording with one or more sinks (file, live viewer, spawned
//! viewer), the blueprint it opens on, and the mapping of each record to an archetype.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Context, Result};
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintActivation, Horizontal, Spatial2DView, TextLogView, TimePanel, TimeSeriesView,
    Vertical,
};
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::RecordingStream;

use crate::machine::{Record, Stamp};

/// One output of the recording (`--rerun save=PATH`, `connect=URL`, `spawn`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// An .rrd file.
    Save(PathBuf),
    /// A running viewer's gRPC proxy, e.g. rerun+http://127.0.0.1:9876/proxy.
    Connect(String),
    /// Start `rerun` from PATH and stream to it.
    Spawn,
}

impl std::str::FromStr for Target {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.split_once('=') {
            Some(("save", path)) if !path.is_empty() => Ok(Self::Save(path.into())),
            Some(("connect", url)) if url.starts_with("rerun+http") => Ok(Self::Connect(url.into())),
            None if s == "spawn" => Ok(Self::Spawn),
            _ => Err(format!("`{s}`: expected save=PATH, connect=rerun+http://HOST:PORT/proxy or spawn")),
        }
    }
}

/// The recording of run `run`, streaming to every target, with the blueprint sent first.
pub fn open(run: &str, targets: &[Target], robots: Option<u64>) -> Result<RecordingStream> {
    if targets.is_empty() {
        bail!("no --rerun target");
    }
    let rec = rerun::RecordingStreamBuilder::new("timeless")
        .recording_id(run)
        .buffered()
        .map_err(|e| anyhow!("{e}"))
        .context("creating the recording")?;
    let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
    for target in targets {
        match target {
            Target::Save(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                }
                sinks.push(Box::new(FileSink::new(path).map_err(|e| anyhow!("{e}")).context("opening the .rrd")?));
            }
            Target::Connect(url) => {
                let uri = url.parse().map_err(|e| anyhow!("invalid value for `rerun`: {url}: {e}"))?;
                sinks.push(Box::new(GrpcSink::new(uri)));
            }
            Target::Spawn => {
                // The viewer's gRPC server listens on 0.0.0.0 by default: loopback unless asked.
                let opts =
                    rerun::SpawnOptions { extra_args: vec!["--bind".into(), "127.0.0.1".into()], ..Default::default() };
                rerun::spawn(&opts).map_err(|e| {
                    anyhow!(
                        "--rerun spawn: could not start `rerun` ({e}); install it with pip install rerun-sdk==0.36.3"
                    )
                })?;
                let url = format!("rerun+http://{}/proxy", opts.connect_addr());
                sinks.push(Box::new(GrpcSink::new(url.parse().map_err(|e| anyhow!("{url}: {e}"))?)));
            }
        }
    }
    rec.set_sinks(sinks);
    robots
        .map_or_else(blueprint, fleet_blueprint)
        .send(&rec, BlueprintActivation { make_active: true, make_default: true })
        .map_err(|e| anyhow!("{e}"))?;
    Ok(rec)
}

/// A fleet's layout: one row per robot (its state, control, and intervals, from its own entity
/// tree `robot/<i>/`), the shared cost curve along the bottom.
pub fn fleet_blueprint(robots: u64) -> Blueprint {
    let rows: Vec<_> = (0..robots)
        .map(|i| {
            Horizontal::new([
                TimeSeriesView::new(format!("robot {i}: state x(t)")).with_origin(format!("/robot/{i}/state")).into(),
                TimeSeriesView::new(format!("robot {i}: control u(t)"))
                    .with_origin(format!("/robot/{i}/control"))
                    .into(),
                TimeSeriesView::new(format!("robot {i}: latency and interval"))
                    .with_origin(format!("/robot/{i}/timing"))
                    .into(),
            ])
            .into()
        })
        .collect();
    let bottom = Horizontal::new([
        TimeSeriesView::new("eval cost and its references (shared policy)").with_origin("/cost").into(),
        TimeSeriesView::new("model prediction error").with_origin("/model").into(),
        TextLogView::new("events").with_origin("/").into(),
    ])
    .with_column_shares([3.0, 1.5, 1.5]);
    Blueprint::new(Vertical::new([Vertical::new(rows).into(), bottom.into()]).with_row_shares([3.0, 1.0]))
        .with_time_panel(TimePanel::new().with_timeline("wall_time"))
}

/// State and control series on the left, phase portrait and interval histogram on the right,
/// the cost curve along the bottom.
pub fn blueprint() -> Blueprint {
    let left = Vertical::new([
        TimeSeriesView::new("state x(t)").with_origin("/state").into(),
        TimeSeriesView::new("control u(t)").with_origin("/control").into(),
    ]);
    let right = Vertical::new([
        Spatial2DView::new("phase portrait (x0, x1)").with_origin("/phase").into(),
        Spatial2DView::new("the plant (cart-pole, pendulum)").with_origin("/drawing").into(),
        BarChartView::new("control interval histogram").with_origin("/timing/interval_histogram").into(),
        TimeSeriesView::new("latency and interval").with_origin("/timing").into(),
    ]);
    let bottom = Horizontal::new([
        TimeSeriesView::new("eval cost and its references").with_origin("/cost").into(),
        TimeSeriesView::new("model error and ensemble spread").with_origin("/model").into(),
        TextLogView::new("events").with_origin("/log").into(),
    ])
    .with_column_shares([3.0, 1.5, 1.5]);
    // Opened on wall time, where every view has data: the episodes' trajectories one after the
    // other, the cost curve as it was evaluated. `sim_time` overlays the episodes; `episode`
    // indexes the costs.
    Blueprint::new(
        Vertical::new([Horizontal::new([left.into(), right.into()]).into(), bottom.into()]).with_row_shares([3.0, 1.0]),
    )
    .with_time_panel(TimePanel::new().with_timeline("wall_time"))
}

/// Every call is stamped explicitly: time settings persist per thread in the SDK.
fn stamp(rec: &RecordingStream, s: &Stamp) {
    rec.reset_time();
    rec.set_time_sequence("episode", s.episode as i64);
    if let Some(t) = s.sim_time {
        rec.set_duration_secs("sim_time", t);
    }
    if s.wall_ns > 0 {
        rec.set_timestamp_nanos_since_epoch("wall_time", s.wall_ns as i64);
    }
}

/// Logs one record.
pub fn log(rec: &RecordingStream, record: &Record) -> Result<()> {
    let result = match record {
        Record::Scalar { path, stamp: s, value } => {
            stamp(rec, s);
            rec.log(path.as_str(), &rerun::Scalars::new([*value]))
        }
        Record::Strip { path, stamp: s, points } => {
            stamp(rec, s);
            rec.log(path.as_str(), &rerun::LineStrips2D::new([points.clone()]))
        }
        Record::Bars { path, stamp: s, counts } => {
            stamp(rec, s);
            rec.log(path.as_str(), &rerun::BarChart::new(counts.clone()))
        }
        Record::CartPole { path, stamp: s, cart, angle } => {
            stamp(rec, s);
            // A 0.4 × 0.2 m cart on the track, a 1 m pole from its top (θ from upright).
            let (x, a) = (*cart as f32, *angle as f32);
            let top = [x, 0.1];
            let tip = [x + a.sin(), 0.1 + a.cos()];
            rec.log(format!("{path}/cart").as_str(), &rerun::Boxes2D::from_centers_and_sizes([[x, 0.0]], [[0.4, 0.2]]))
                .and_then(|()| rec.log(format!("{path}/pole").as_str(), &rerun::LineStrips2D::new([[top, tip]])))
                .and_then(|()| {
                    rec.log(
                        format!("{path}/track").as_str(),
                        &rerun::LineStrips2D::new([[[-2.4f32, -0.1], [2.4, -0.1]]]),
                    )
                })
        }
        Record::Pendulum { path, stamp: s, angle } => {
            stamp(rec, s);
            // A 1 m rod from the pivot (θ from upright), its bob a point.
            let tip = [(*angle as f32).sin(), (*angle as f32).cos()];
            rec.log(format!("{path}/rod").as_str(), &rerun::LineStrips2D::new([[[0.0f32, 0.0], tip]]))
                .and_then(|()| rec.log(format!("{path}/bob").as_str(), &rerun::Points2D::new([tip]).with_radii([0.08])))
        }
        Record::Acrobot { path, stamp: s, link1, link2 } => {
            stamp(rec, s);
            // Two 1 m links from the shoulder, each at its angle from upright.
            let (a, b) = (*link1 as f32, *link2 as f32);
            let knee = [a.sin(), a.cos()];
            let tip = [knee[0] + b.sin(), knee[1] + b.cos()];
            rec.log(format!("{path}/links").as_str(), &rerun::LineStrips2D::new([[[0.0f32, 0.0], knee, tip]])).and_then(
                |()| rec.log(format!("{path}/joints").as_str(), &rerun::Points2D::new([knee, tip]).with_radii([0.05])),
            )
        }
        Record::Text { path, stamp: s, text } => {
            stamp(rec, s);
            rec.log(path.as_str(), &rerun::TextLog::new(text.as_str()))
        }
        Record::Style { path, name, color } => rec.log_static(
            path.as_str(),
            &rerun::SeriesLines::new()
                .with_names([name.as_str()])
                .with_colors([rerun::Color::from_unmultiplied_rgba(color[0], color[1], color[2], color[3])]),
        ),
    };
    result.map_err(|e| anyhow!("{e}"))
}
