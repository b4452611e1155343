//! The viz node's machine: what arrives on the wire, turned into records to log. No rerun here:
//! the records are plain data, so every transition is tested without a viewer.

use std::collections::BTreeMap;

use timeless_msgs::{Command, EpisodeEvent, EpisodeKind, Eval, LearnerReport, Observation, PlantState, PolicyMsg};
use timeless_node::{Event, Machine};

/// What viz reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum VizIn {
    /// What a robot's nodes publish: fleet robot `i`'s (logged under `robot/<i>/`; the cost
    /// curve, policies and reports stay shared at the top), or the stack's one robot's (`None`).
    Robot(Option<u64>, RobotIn),
    /// An evaluation.
    Eval(Eval),
    /// A published policy.
    Policy(PolicyMsg),
    /// The learner's report of an episode.
    Report(LearnerReport),
}

/// What one robot's nodes publish that viz records.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotIn {
    /// The plant's state.
    State(PlantState),
    /// An observation.
    Obs(Observation),
    /// A command.
    Cmd(Command),
    /// An episode event.
    Episode(EpisodeEvent),
}

/// When a record happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamp {
    /// Episode time (seconds), if the record lives on one.
    pub sim_time: Option<f64>,
    /// The episode.
    pub episode: u64,
    /// Wall time of the source (ns since the epoch).
    pub wall_ns: u64,
}

/// One thing to log.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A scalar of a time series.
    Scalar {
        /// Entity path.
        path: String,
        /// When.
        stamp: Stamp,
        /// The value.
        value: f64,
    },
    /// A polyline (the phase portrait of an episode).
    Strip {
        /// Entity path.
        path: String,
        /// When.
        stamp: Stamp,
        /// The points.
        points: Vec<[f32; 2]>,
    },
    /// A bar chart (the histogram of an episode's control intervals).
    Bars {
        /// Entity path.
        path: String,
        /// When.
        stamp: Stamp,
        /// Counts per bin.
        counts: Vec<f64>,
    },
    /// The cart-pole drawn in 2D: the cart a box at `cart` (m), the pole a line at `angle`
    /// (rad from upright).
    CartPole {
        /// Entity path (one per episode).
        path: String,
        /// When.
        stamp: Stamp,
        /// Cart position.
        cart: f64,
        /// Pole angle.
        angle: f64,
    },
    /// The pendulum drawn in 2D: a 1 m rod from the pivot at `angle` (rad from upright).
    Pendulum {
        /// Entity path (one per episode).
        path: String,
        /// When.
        stamp: Stamp,
        /// Rod angle.
        angle: f64,
    },
    /// The acrobot drawn in 2D: two 1 m links from the shoulder, each at its own angle from
    /// upright (`link1`, `link2`, rad).
    Acrobot {
        /// Entity path (one per episode).
        path: String,
        /// When.
        stamp: Stamp,
        /// First link's angle from upright.
        link1: f64,
        /// Second link's angle from upright (not relative to the first).
        link2: f64,
    },
    /// A line of text (policy versions, node events).
    Text {
        /// Entity path.
        path: String,
        /// When.
        stamp: Stamp,
        /// The text.
        text: String,
    },
    /// The style of a series, logged once (static).
    Style {
        /// Entity path.
        path: String,
        /// Its name in the legend.
        name: String,
        /// RGBA.
        color: [u8; 4],
    },
}

impl Record {
    /// The same record under `prefix/` (a fleet robot's entity tree).
    pub fn under(mut self, prefix: &str) -> Self {
        let path = match &mut self {
            Self::Scalar { path, .. }
            | Self::Strip { path, .. }
            | Self::Bars { path, .. }
            | Self::CartPole { path, .. }
            | Self::Pendulum { path, .. }
            | Self::Acrobot { path, .. }
            | Self::Text { path, .. }
            | Self::Style { path, .. } => path,
        };
        *path = format!("{prefix}/{path}");
        self
    }
}

/// How a plant is drawn, from its spec: a cart-pole (n = 4: cart, angle, …; Gymnasium's
/// InvertedPendulum is one), a pendulum (n = 2: angle, rate), an acrobot (n = 4: the two links'
/// angles from upright, their rates), or not at all.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
enum Drawing {
    #[default]
    None,
    CartPole,
    Pendulum,
    Acrobot,
}

impl Drawing {
    fn of(spec: &timeless_msgs::PlantSpec) -> Self {
        let name = &spec.simulator;
        match (spec.n, spec.m) {
            (4, 1) if name.contains("cartpole") || name.contains("InvertedPendulum") => Self::CartPole,
            (4, 1) if name.contains("acrobot") || name.contains("Acrobot") => Self::Acrobot,
            (2, 1) if name.contains("pendulum") || name.contains("Pendulum") => Self::Pendulum,
            _ => Self::None,
        }
    }
}

/// Bins of the interval histogram, over [0, 3·dt_mean].
pub const BINS: usize = 30;

/// What viz keeps per episode.
#[derive(Debug, Default)]
struct EpisodeTrace {
    phase: Vec<[f32; 2]>,
    deliveries: Vec<f64>,
}

/// The viz node's machine.
#[derive(Debug, Default)]
pub struct VizMachine {
    state_names: Vec<String>,
    control_names: Vec<String>,
    drawing: Drawing,
    styled: BTreeMap<String, ()>,
    traces: BTreeMap<u64, EpisodeTrace>,
    rejected: u64,
    /// A fleet's robots, each with its own traces and styles.
    robots: BTreeMap<u64, VizMachine>,
}

/// Colours for series, cycled.
const PALETTE: [[u8; 4]; 8] = [
    [31, 119, 180, 255],
    [255, 127, 14, 255],
    [44, 160, 44, 255],
    [214, 39, 40, 255],
    [148, 103, 189, 255],
    [140, 86, 75, 255],
    [227, 119, 194, 255],
    [127, 127, 127, 255],
];

impl VizMachine {
    /// A machine with nothing seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A machine that labels series with the plant's names, and draws a cart-pole plant.
    pub fn for_plant(spec: &timeless_msgs::PlantSpec) -> Self {
        Self {
            state_names: spec.state_names.clone(),
            control_names: spec.control_names.clone(),
            drawing: Drawing::of(spec),
            ..Self::default()
        }
    }

    fn style(&mut self, path: &str, name: &str, color: [u8; 4], out: &mut Vec<Record>) {
        if self.styled.insert(path.to_string(), ()).is_none() {
            out.push(Record::Style { path: path.into(), name: name.into(), color });
        }
    }

    fn state(&mut self, s: PlantState, out: &mut Vec<Record>) {
        let stamp = Stamp { sim_time: Some(s.t), episode: s.episode, wall_ns: s.header.wall_time_ns };
        for (i, v) in s.x.iter().enumerate() {
            let path = format!("state/ep{:03}/x{i}", s.episode);
            let name = self.state_names.get(i).cloned().unwrap_or_else(|| format!("x{i}"));
            self.style(&path, &name, PALETTE[i % PALETTE.len()], out);
            out.push(Record::Scalar { path, stamp, value: *v });
        }
        for (i, v) in s.u.iter().enumerate() {
            let path = format!("control/ep{:03}/u{i}", s.episode);
            let name = self.control_names.get(i).cloned().unwrap_or_else(|| format!("u{i}"));
            self.style(&path, &name, PALETTE[i % PALETTE.len()], out);
            out.push(Record::Scalar { path, stamp, value: *v });
        }
        let path = format!("drawing/ep{:03}", s.episode);
        match (self.drawing, s.x.len()) {
            (Drawing::CartPole, 4) => out.push(Record::CartPole { path, stamp, cart: s.x[0], angle: s.x[1] }),
            (Drawing::Pendulum, 2) => out.push(Record::Pendulum { path, stamp, angle: s.x[0] }),
            (Drawing::Acrobot, 4) => out.push(Record::Acrobot { path, stamp, link1: s.x[0], link2: s.x[1] }),
            _ => {}
        }
        if s.x.len() >= 2 {
            let trace = self.traces.entry(s.episode).or_default();
            trace.phase.push([s.x[0] as f32, s.x[1] as f32]);
            // Re-log the portrait every 10 points: cheap, and live viewers see it grow.
            if trace.phase.len() % 10 == 1 {
                out.push(Record::Strip {
                    path: format!("phase/ep{:03}", s.episode),
                    stamp,
                    points: trace.phase.clone(),
                });
            }
        }
    }

    fn obs(&mut self, o: Observation, out: &mut Vec<Record>) {
        let delivered = o.t_delivered;
        let stamp = Stamp { sim_time: Some(delivered), episode: o.episode, wall_ns: o.header.wall_time_ns };
        let path = format!("timing/ep{:03}/latency", o.episode);
        self.style(&path, "observation latency (s)", PALETTE[3], out);
        out.push(Record::Scalar { path, stamp, value: o.latency() });
        let trace = self.traces.entry(o.episode).or_default();
        let last = trace.deliveries.last().copied();
        trace.deliveries.push(delivered);
        if let Some(last) = last {
            let path = format!("timing/ep{:03}/interval", o.episode);
            self.style(&path, "control interval (s)", PALETTE[0], out);
            out.push(Record::Scalar { path, stamp, value: delivered - last });
        }
        // Older episodes are done: keep memory bounded over a long run.
        while self.traces.len() > 4 {
            self.traces.pop_first();
        }
    }

    fn end(&mut self, e: &EpisodeEvent, out: &mut Vec<Record>) {
        let Some(trace) = self.traces.get(&e.episode) else { return };
        let stamp = Stamp { sim_time: None, episode: e.episode, wall_ns: e.header.wall_time_ns };
        let hs: Vec<f64> = trace.deliveries.windows(2).map(|w| w[1] - w[0]).collect();
        if !hs.is_empty() {
            out.push(Record::Bars { path: "timing/interval_histogram".into(), stamp, counts: histogram(&hs) });
        }
        if !trace.phase.is_empty() {
            out.push(Record::Strip { path: format!("phase/ep{:03}", e.episode), stamp, points: trace.phase.clone() });
        }
    }

    fn eval(&mut self, e: Eval, out: &mut Vec<Record>) {
        let stamp = Stamp { sim_time: None, episode: e.episode, wall_ns: e.header.wall_time_ns };
        for (path, name, color, value) in [
            ("cost/eval", "eval cost", PALETTE[0], Some(e.eval_cost)),
            ("cost/optimum", "J* (optimum)", PALETTE[2], e.optimum),
            ("cost/static_optimum", "best static gain", PALETTE[1], e.static_optimum),
            (
                "cost/reference",
                "reference (LQR of the linearisation)",
                PALETTE[3],
                e.reference_cost.filter(|_| e.optimum.is_none()),
            ),
        ] {
            let Some(value) = value else { continue };
            self.style(path, name, color, out);
            out.push(Record::Scalar { path: path.into(), stamp, value });
        }
    }
}

/// Counts of `hs` in [`BINS`] bins over [0, 3·mean].
pub fn histogram(hs: &[f64]) -> Vec<f64> {
    let mean = hs.iter().sum::<f64>() / hs.len() as f64;
    let width = 3.0 * mean / BINS as f64;
    let mut counts = vec![0.0; BINS];
    for h in hs {
        let bin = ((h / width) as usize).min(BINS - 1);
        counts[bin] += 1.0;
    }
    counts
}

impl VizMachine {
    /// What a robot's node published, logged at this machine's paths.
    fn robot_input(&mut self, input: RobotIn, out: &mut Vec<Record>) {
        match input {
            RobotIn::State(s) => self.state(s, out),
            RobotIn::Obs(o) => self.obs(o, out),
            RobotIn::Cmd(_) => {}
            RobotIn::Episode(e) => match e.kind {
                EpisodeKind::End => self.end(&e, out),
                EpisodeKind::Start => out.push(Record::Text {
                    path: "log/events".into(),
                    stamp: Stamp { sim_time: Some(0.0), episode: e.episode, wall_ns: e.header.wall_time_ns },
                    text: format!(
                        "episode {} attempt {} starts with policy {}",
                        e.episode, e.attempt, e.policy_version
                    ),
                }),
                EpisodeKind::Shutdown => {}
            },
        }
    }
}

impl Machine for VizMachine {
    type In = VizIn;
    type Out = Record;

    fn handle(&mut self, _now: f64, event: Event<VizIn>, out: &mut Vec<Record>) {
        match event {
            Event::Input(VizIn::Robot(None, input)) => self.robot_input(input, out),
            Event::Input(VizIn::Eval(e)) => self.eval(e, out),
            Event::Input(VizIn::Robot(Some(i), input)) => {
                if !self.robots.contains_key(&i) {
                    let labelled = Self {
                        state_names: self.state_names.clone(),
                        control_names: self.control_names.clone(),
                        drawing: self.drawing,
                        ..Self::default()
                    };
                    self.robots.insert(i, labelled);
                }
                let robot = self.robots.get_mut(&i).expect("inserted");
                let mut records = Vec::new();
                robot.robot_input(input, &mut records);
                let prefix = format!("robot/{i}");
                out.extend(records.into_iter().map(|r| r.under(&prefix)));
            }
            Event::Input(VizIn::Report(r)) => {
                let stamp = Stamp { sim_time: None, episode: r.episode, wall_ns: r.header.wall_time_ns };
                for (path, name, color, value) in [
                    ("model/prediction_error", "model prediction error (relative)", PALETTE[4], r.model_error),
                    ("model/ensemble_spread", "ensemble members' spread (relative)", PALETTE[5], r.model_spread),
                ] {
                    let Some(value) = value else { continue };
                    self.style(path, name, color, out);
                    out.push(Record::Scalar { path: path.into(), stamp, value });
                }
            }
            Event::Input(VizIn::Policy(p)) => out.push(Record::Text {
                path: "log/events".into(),
                stamp: Stamp { sim_time: None, episode: p.version.saturating_sub(1), wall_ns: p.header.wall_time_ns },
                text: format!("policy {} published ({} parameters)", p.version, p.params.len()),
            }),
            Event::Peer { node, up } => out.push(Record::Text {
                path: "log/events".into(),
                stamp: Stamp { sim_time: None, episode: self.traces.keys().last().copied().unwrap_or(0), wall_ns: 0 },
                text: format!("node {node} {}", if up { "up" } else { "down" }),
            }),
            Event::Start | Event::Tick => {}
        }
    }

    fn rejected(&self) -> u64 {
        self.rejected + self.robots.values().map(|r| r.rejected).sum::<u64>()
    }
}
