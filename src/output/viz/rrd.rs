//! Scenes streamed to rerun: written to an `.rrd` file, sent to a running viewer, or to one
//! spawned for the purpose, each with a blueprint that opens on the right views.
//!
//! Every scene sits below its own root (`failures/<k>_ep<id>` or `diagnose/<k>/<side>`):
//! `world/table`, `world/blocks` (boxes with their orientations and colours, labelled by
//! index), `world/gripper` (the two finger pads and the grip point), `world/goal` (the goal's
//! target configuration as wireframe boxes) and `world/relations` (a line per goal predicate,
//! green while it holds, red while it does not); `reward`, `unmet_entries` and
//! `predicates/{goal,other}/<entry>` or `distance_to_target/block_<i>` as scalars; and `log`,
//! the text log with the classification. Time is the `step` sequence (0 the start state) and
//! `sim_time` (s, 0.04 s per control step).
//!
//! The file's bytes are not reproducible (rerun stamps rows with time-based ids); its
//! contents are: [`read_rrd`] lists them for tests.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial3DView, Tabs, TextLogView, TimeSeriesView,
    Vertical,
};
use rerun::{RecordingStream, RecordingStreamBuilder};

use super::scene::{NoteLevel, Scene};
use crate::sim::goals::GoalKind;
use crate::sim::world::{
    BLOCK_HALF_M, CONTROL_DT_SECS, PAD_HALF_M, TABLE_CENTRE_M, TABLE_HALF_M, TABLE_TOP_Z_M,
};

/// The application id of every recording.
pub const APP_ID: &str = "autotelic";
/// The viewer address `--rerun connect` uses when none is given.
pub const DEFAULT_CONNECT: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Where scenes go.
#[derive(Clone, Debug, PartialEq)]
pub enum RerunSink {
    /// An `.rrd` file, written as `<path>.part` and renamed when complete (a recording that
    /// fails or is dropped before [`Recorder::finish`] removes its `.part`).
    File(PathBuf),
    /// A running viewer (or server) at this gRPC proxy URL.
    Connect(String),
    /// A viewer started for the purpose (`rerun` on the PATH).
    Spawn,
}

/// Why scenes could not be streamed or read back.
#[derive(Debug, thiserror::Error)]
pub enum RrdError {
    #[error("--rerun {given}: {reason}")]
    Usage { given: String, reason: String },
    #[error("rerun ({sink}): {reason}")]
    Stream { sink: String, reason: String },
    #[error("{}: {reason}", path.display())]
    Read { path: PathBuf, reason: String },
}

impl RerunSink {
    /// Parses the words after `--rerun`: none or `file [PATH]` (default `default_file`),
    /// `connect [ADDR]` (`host:port`, or a full `rerun+http://.../proxy` URL), `spawn`, or `off`
    /// (`None`).
    pub fn parse(words: &[String], default_file: &Path) -> Result<Option<RerunSink>, RrdError> {
        let given = words.join(" ");
        let usage = |reason: &str| RrdError::Usage {
            given: given.clone(),
            reason: reason.to_string(),
        };
        match words {
            [] => Ok(Some(RerunSink::File(default_file.to_path_buf()))),
            [mode] if mode == "file" => Ok(Some(RerunSink::File(default_file.to_path_buf()))),
            [mode, path] if mode == "file" => Ok(Some(RerunSink::File(PathBuf::from(path)))),
            [mode] if mode == "off" => Ok(None),
            [mode] if mode == "spawn" => Ok(Some(RerunSink::Spawn)),
            [mode] if mode == "connect" => Ok(Some(RerunSink::Connect(DEFAULT_CONNECT.into()))),
            [mode, addr] if mode == "connect" => {
                let url = if addr.contains("://") {
                    addr.clone()
                } else if addr.contains(':') {
                    format!("rerun+http://{addr}/proxy")
                } else {
                    return Err(usage("the address is host:port or a rerun+http:// URL"));
                };
                Ok(Some(RerunSink::Connect(url)))
            }
            [mode, ..] if !["file", "connect", "spawn", "off"].contains(&mode.as_str()) => Err(
                usage("the mode is one of file [PATH], connect [ADDR], spawn, off"),
            ),
            _ => Err(usage("too many words for this mode")),
        }
    }

    fn describe(&self) -> String {
        match self {
            RerunSink::File(p) => p.display().to_string(),
            RerunSink::Connect(url) => url.clone(),
            RerunSink::Spawn => "spawned viewer".into(),
        }
    }
}

/// How long `connect` waits for a viewer's port to accept a connection.
pub const CONNECT_TIMEOUT_SECS: u64 = 3;

/// Whether something accepts TCP connections at the host and port of a `rerun+http://` URL.
fn check_listening(url: &str) -> Result<(), String> {
    use std::net::ToSocketAddrs;
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let authority = rest.split('/').next().unwrap_or(rest);
    let addrs: Vec<_> = authority
        .to_socket_addrs()
        .map_err(|e| format!("{authority}: {e}"))?
        .collect();
    let timeout = std::time::Duration::from_secs(CONNECT_TIMEOUT_SECS);
    if addrs
        .iter()
        .any(|a| std::net::TcpStream::connect_timeout(a, timeout).is_ok())
    {
        Ok(())
    } else {
        Err(format!(
            "no viewer listens at {authority} (start one with `rerun`, or use --rerun spawn)"
        ))
    }
}

/// An open stream of scenes: [`Recorder::log_scene`] each, then [`Recorder::finish`].
///
/// Dropped before `finish` succeeds (an error midway), a file recording removes its `.part`:
/// a failed report leaves no half-written file beside the complete ones.
pub struct Recorder {
    // Declared first so that the file sink closes before `part` removes the file.
    rec: RecordingStream,
    sink: RerunSink,
    scenes: usize,
    part: PartFile,
}

/// The `.part` file of a file recording, removed on drop unless [`PartFile::keep`] was called.
struct PartFile(Option<PathBuf>);

impl PartFile {
    fn keep(&mut self) {
        self.0 = None;
    }
}

impl Drop for PartFile {
    fn drop(&mut self) {
        if let Some(path) = self.0.take() {
            // Nothing more can be said from a destructor; the caller reports the error that
            // brought it here.
            let _ = std::fs::remove_file(path);
        }
    }
}

fn part_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    path.with_file_name(name)
}

impl Recorder {
    /// Opens `sink` for the recording `recording_id` (the same id for the same input, so a
    /// viewer groups reruns of one report), sending `blueprint` first.
    pub fn open(
        sink: &RerunSink,
        recording_id: &str,
        blueprint: Blueprint,
    ) -> Result<Recorder, RrdError> {
        let fail = |e: &dyn std::fmt::Display| RrdError::Stream {
            sink: sink.describe(),
            reason: e.to_string(),
        };
        let builder = RecordingStreamBuilder::new(APP_ID)
            .recording_id(recording_id)
            .default_enabled(true)
            .send_properties(false)
            .with_blueprint(blueprint);
        let mut part = PartFile(None);
        let rec = match sink {
            RerunSink::File(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| fail(&e))?;
                }
                part = PartFile(Some(part_path(path)));
                builder.save(part_path(path)).map_err(|e| fail(&e))?
            }
            RerunSink::Connect(url) => {
                // The SDK would buffer and retry for ever: check that someone listens first.
                check_listening(url).map_err(|e| fail(&e))?;
                builder
                    .connect_grpc_opts(url.as_str())
                    .map_err(|e| fail(&e))?
            }
            RerunSink::Spawn => builder.spawn().map_err(|e| fail(&e))?,
        };
        Ok(Recorder {
            rec,
            sink: sink.clone(),
            scenes: 0,
            part,
        })
    }

    /// Logs every entity of `scene` at every step.
    pub fn log_scene(&mut self, scene: &Scene) -> Result<(), RrdError> {
        log_scene(&self.rec, scene).map_err(|e| RrdError::Stream {
            sink: self.sink.describe(),
            reason: e.to_string(),
        })?;
        self.scenes += 1;
        Ok(())
    }

    /// Flushes everything (for a file: then renames it into place) and says, in one line, where
    /// it went.
    pub fn finish(self) -> Result<String, RrdError> {
        let fail = |e: &dyn std::fmt::Display| RrdError::Stream {
            sink: self.sink.describe(),
            reason: e.to_string(),
        };
        self.rec
            .flush_with_timeout(std::time::Duration::from_secs(30))
            .map_err(|e| fail(&e))?;
        // Dropping the last handle closes the file sink.
        let Recorder {
            rec,
            sink,
            scenes,
            mut part,
        } = self;
        drop(rec);
        if let RerunSink::File(path) = &sink {
            std::fs::rename(part_path(path), path).map_err(|e| RrdError::Stream {
                sink: sink.describe(),
                reason: e.to_string(),
            })?;
            part.keep();
        }
        Ok(match &sink {
            RerunSink::File(path) => {
                format!("wrote {} ({scenes} scenes for rerun)", path.display())
            }
            other => format!("sent {scenes} scenes to rerun ({})", other.describe()),
        })
    }
}

/// Block colours, by index (RGB).
const BLOCK_RGB: [[u8; 3]; 6] = [
    [214, 39, 40],
    [44, 160, 44],
    [31, 119, 180],
    [255, 187, 34],
    [148, 103, 189],
    [23, 190, 207],
];

fn block_color(b: usize, alpha: u8) -> rerun::Color {
    let [r, g, bl] = BLOCK_RGB[b % BLOCK_RGB.len()];
    rerun::Color::from_unmultiplied_rgba(r, g, bl, alpha)
}

/// Logs one scene below its root.
fn log_scene(rec: &RecordingStream, scene: &Scene) -> rerun::RecordingStreamResult<()> {
    let root = scene.root.as_str();
    let world = format!("{root}/world");
    rec.reset_time();
    rec.log_static(world.as_str(), &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    // The table's top slab only (2 cm): the whole table would dwarf the 5 cm blocks in the
    // view's automatic framing.
    let [tx, ty, _] = TABLE_CENTRE_M;
    let [hx, hy, _] = TABLE_HALF_M;
    rec.log_static(
        format!("{world}/table"),
        &rerun::Boxes3D::from_centers_and_half_sizes(
            [[tx, ty, TABLE_TOP_Z_M - 0.01]],
            [[hx, hy, 0.01]],
        )
        .with_colors([rerun::Color::from_unmultiplied_rgba(150, 120, 90, 255)])
        .with_fill_mode(rerun::FillMode::Solid),
    )?;
    let n = scene.layout.n_blocks;
    let labels: Vec<String> = (0..n).map(|b| b.to_string()).collect();
    if let Some(targets) = &scene.targets {
        rec.log_static(
            format!("{world}/goal"),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                targets.iter().copied(),
                std::iter::repeat_n([BLOCK_HALF_M; 3], n),
            )
            .with_colors((0..n).map(|b| block_color(b, 255)))
            .with_fill_mode(rerun::FillMode::MajorWireframe)
            .with_labels(labels.iter().map(|l| format!("{l} target"))),
        )?;
    }
    for (t, s) in scene.states.iter().enumerate() {
        rec.set_time_sequence("step", t as i64);
        rec.set_duration_secs("sim_time", t as f64 * CONTROL_DT_SECS as f64);
        rec.log(
            format!("{world}/blocks"),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                s.blocks.iter().copied(),
                std::iter::repeat_n([BLOCK_HALF_M; 3], n),
            )
            .with_quaternions(s.rotations.iter().map(|&q| rerun::Quaternion::from_xyzw(q)))
            .with_colors((0..n).map(|b| block_color(b, 255)))
            .with_fill_mode(rerun::FillMode::Solid)
            .with_labels(labels.iter().cloned()),
        )?;
        let [gx, gy, gz] = s.grip;
        let pads = [1.0f32, -1.0]
            .iter()
            .zip(s.fingers)
            .map(|(side, opening)| [gx, gy + side * (opening + PAD_HALF_M[1]), gz]);
        rec.log(
            format!("{world}/gripper/pads"),
            &rerun::Boxes3D::from_centers_and_half_sizes(pads, [PAD_HALF_M, PAD_HALF_M])
                .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                .with_fill_mode(rerun::FillMode::Solid),
        )?;
        rec.log(
            format!("{world}/gripper/grip_point"),
            &rerun::Points3D::new([s.grip])
                .with_radii([0.006])
                .with_colors([rerun::Color::from_rgb(20, 20, 20)]),
        )?;
        if scene.goal_kind == GoalKind::Semantic {
            let mut strips = Vec::new();
            let mut colors = Vec::new();
            let mut names = Vec::new();
            for i in 0..scene.layout.semantic_len() {
                if scene.desired[i] <= 0.0 {
                    continue;
                }
                let (_, a, b) = super::scene::entry_pair(scene.layout, i);
                strips.push(vec![s.blocks[a], s.blocks[b]]);
                colors.push(if s.achieved[i] > 0.0 {
                    rerun::Color::from_rgb(40, 200, 60)
                } else {
                    rerun::Color::from_rgb(230, 40, 40)
                });
                names.push(super::scene::entry_name(scene.layout, i));
            }
            rec.log(
                format!("{world}/relations"),
                &rerun::LineStrips3D::new(strips)
                    .with_colors(colors)
                    .with_radii([0.002])
                    .with_labels(names),
            )?;
        }
        for series in &scene.series {
            if let Some(&v) = series.values.get(t) {
                rec.log(
                    format!("{root}/{}", series.path),
                    &rerun::Scalars::single(v as f64),
                )?;
            }
        }
        for note in scene.notes.iter().filter(|n| n.step as usize == t) {
            let level = match note.level {
                NoteLevel::Info => rerun::TextLogLevel::INFO,
                NoteLevel::Warn => rerun::TextLogLevel::WARN,
                NoteLevel::Error => rerun::TextLogLevel::ERROR,
            };
            rec.log(
                format!("{root}/log"),
                &rerun::TextLog::new(note.text.as_str()).with_level(level),
            )?;
        }
    }
    Ok(())
}

/// The views of one scene: the 3-D world above, the time series and the text log below.
fn scene_views(scene: &Scene, name: &str) -> ContainerLike {
    let root = &scene.root;
    let series_contents = match scene.goal_kind {
        GoalKind::Semantic => vec![
            format!("+ {root}/reward"),
            format!("+ {root}/unmet_entries"),
            format!("+ {root}/predicates/goal/**"),
        ],
        GoalKind::Continuous => vec![
            format!("+ {root}/reward"),
            format!("+ {root}/unmet_entries"),
            format!("+ {root}/distance_to_target/**"),
        ],
    };
    Vertical::new([
        Spatial3DView::new(format!("{name}: 3-D"))
            .with_origin(format!("{root}/world"))
            .into(),
        Horizontal::new([
            TimeSeriesView::new(format!("{name}: goal predicates and reward"))
                .with_origin(root.as_str())
                .with_contents(series_contents)
                .into(),
            TextLogView::new(format!("{name}: log"))
                .with_origin(format!("{root}/log"))
                .into(),
        ])
        .with_column_shares([0.6, 0.4])
        .into(),
    ])
    .with_row_shares([0.62, 0.38])
    .with_name(name)
    .into()
}

/// One tab per scene, named by `tab_names` (same length).
pub fn tabs_blueprint(scenes: &[&Scene], tab_names: &[String]) -> Blueprint {
    let tabs: Vec<ContainerLike> = scenes
        .iter()
        .zip(tab_names)
        .map(|(s, name)| scene_views(s, name))
        .collect();
    Blueprint::new(Tabs::new(tabs)).with_auto_views(false)
}

/// One tab per pair, the two scenes side by side (left the failing one).
pub fn side_by_side_blueprint(pairs: &[(&Scene, &Scene)], tab_names: &[String]) -> Blueprint {
    let tabs: Vec<ContainerLike> = pairs
        .iter()
        .zip(tab_names)
        .map(|((left, right), name)| {
            Horizontal::new([
                scene_views(left, &format!("{name} failing")),
                scene_views(right, &format!("{name} succeeding")),
            ])
            .with_name(name.as_str())
            .into()
        })
        .collect();
    Blueprint::new(Tabs::new(tabs)).with_auto_views(false)
}

/// What an `.rrd` file holds, as [`read_rrd`] decodes it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RrdContents {
    /// Entity paths of the recording (not the blueprint), without the leading `/`.
    pub entities: BTreeSet<String>,
    /// Timelines of the recording.
    pub timelines: BTreeSet<String>,
    /// Archetype names logged in the recording, e.g. `rerun.archetypes.Boxes3D`.
    pub archetypes: BTreeSet<String>,
    /// Every text-log line, in file order.
    pub texts: Vec<String>,
    /// Entity paths of the blueprint store (its containers and views).
    pub blueprint_entities: BTreeSet<String>,
    /// Whether a blueprint activation command is in the file.
    pub blueprint_activated: bool,
}

/// Decodes an `.rrd` file and lists its entities, timelines, archetypes and text-log lines.
pub fn read_rrd(path: &Path) -> Result<RrdContents, RrdError> {
    use rerun::external::arrow::array::{Array, StringArray};
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let fail = |reason: String| RrdError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut out = RrdContents::default();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        let msg = msg.map_err(|e| fail(e.to_string()))?;
        match msg {
            LogMsg::ArrowMsg(store_id, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| fail(e.to_string()))?;
                let entity = chunk.entity_path().to_string();
                let entity = entity.trim_start_matches('/').to_string();
                if store_id.kind() == rerun::StoreKind::Blueprint {
                    out.blueprint_entities.insert(entity);
                    continue;
                }
                for name in chunk.timelines().keys() {
                    out.timelines.insert(name.to_string());
                }
                let mut columns: Vec<_> = chunk.components().0.values().collect();
                columns.sort_by_key(|c| c.descriptor.component.to_string());
                for column in columns {
                    if let Some(a) = &column.descriptor.archetype {
                        out.archetypes.insert(a.to_string());
                    }
                    if column.descriptor.component.as_str() == "TextLog:text" {
                        if let Some(strings) = column
                            .list_array
                            .values()
                            .as_any()
                            .downcast_ref::<StringArray>()
                        {
                            out.texts.extend(
                                (0..strings.len())
                                    .filter(|&i| strings.is_valid(i))
                                    .map(|i| strings.value(i).to_string()),
                            );
                        }
                    }
                }
                out.entities.insert(entity);
            }
            LogMsg::BlueprintActivationCommand(_) => out.blueprint_activated = true,
            LogMsg::SetStoreInfo(_) => {}
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("autotelic-rrd-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_recording_dropped_before_finish_leaves_no_part_file() {
        let dir = scratch("dropped");
        let path = dir.join("failures.rrd");
        let sink = RerunSink::File(path.clone());
        let recorder = Recorder::open(&sink, "test", tabs_blueprint(&[], &[])).unwrap();
        assert!(
            part_path(&path).exists(),
            "the recording writes its .part while open"
        );
        drop(recorder);
        assert!(
            !part_path(&path).exists(),
            "a failed recording left its .part"
        );
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_finished_recording_is_renamed_into_place() {
        let dir = scratch("finished");
        let path = dir.join("failures.rrd");
        let sink = RerunSink::File(path.clone());
        let recorder = Recorder::open(&sink, "test", tabs_blueprint(&[], &[])).unwrap();
        let said = recorder.finish().unwrap();
        assert!(said.contains("0 scenes"), "{said}");
        assert!(path.exists() && !part_path(&path).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
