//! MCAP logs that Foxglove opens directly: robot links as 3-D primitives in per-link frames
//! (`foxglove.SceneUpdate` + `foxglove.FrameTransforms`), and JSON channels with a jsonschema.
//!
//! Files are written to `<path>.partial` and renamed into place by [`McapLog::finish`], so an
//! interrupted run never leaves a truncated log under the final name.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use alam_robot::{RobotModel, Shape};
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Log, Pose, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, McapWriter, McapWriterHandle, RawChannel, Schema};
use nalgebra::Isometry3;

/// Errors writing a log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be created, written or renamed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP writer: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: foxglove::FoxgloveError,
    },
    /// A log could not be read back.
    #[error("{path}: {why}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        why: String,
    },
}

/// Topic of the robot link geometry.
pub const TOPIC_SCENE: &str = "/robot/scene";
/// Topic of the per-step link frames.
pub const TOPIC_TF: &str = "/tf";
/// Topic of the text log (`foxglove.Log`).
pub const TOPIC_LOG: &str = "/log";

/// An open MCAP log.
pub struct McapLog {
    ctx: Arc<Context>,
    handle: McapWriterHandle<BufWriter<File>>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    text: Channel<Log>,
    json: BTreeMap<String, Arc<RawChannel>>,
    partial: PathBuf,
    path: PathBuf,
}

fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn stamp(t: f64) -> Timestamp {
    let n = ns(t);
    Timestamp::new((n / 1_000_000_000) as u32, (n % 1_000_000_000) as u32)
}

fn pose(iso: &Isometry3<f32>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation;
    Pose {
        position: Some(Vector3 { x: t.x as f64, y: t.y as f64, z: t.z as f64 }),
        orientation: Some(Quaternion { x: q.i as f64, y: q.j as f64, z: q.k as f64, w: q.w as f64 }),
    }
}

/// Frame name of link `link` of env `env` in the logs.
pub fn link_frame(env: usize, link: &str) -> String {
    format!("env{env}/{link}")
}

/// Names of the bodies in `Go1World::body_poses` order: trunk, then hip, thigh, calf per leg.
pub fn body_names(model: &RobotModel) -> Vec<String> {
    std::iter::once(model.trunk.name.clone())
        .chain(model.legs.iter().flat_map(|l| l.bodies.iter().map(|b| b.name.clone())))
        .collect()
}

impl McapLog {
    /// Creates `path` (written as `path.partial` until [`Self::finish`]).
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let partial = partial_path(path);
        let _ = std::fs::remove_file(&partial);
        let ctx = Context::new();
        let handle = McapWriter::new()
            .context(&ctx)
            .create_new_buffered_file(&partial)
            .map_err(|source| LogError::Mcap { path: partial.clone(), source })?;
        let tf = ctx.channel_builder(TOPIC_TF).build::<FrameTransforms>();
        let scene = ctx.channel_builder(TOPIC_SCENE).build::<SceneUpdate>();
        let text = ctx.channel_builder(TOPIC_LOG).build::<Log>();
        Ok(Self { ctx, handle, tf, scene, text, json: BTreeMap::new(), partial, path: path.to_path_buf() })
    }

    /// Logs the robot's collision geometry for envs `0..num_envs`, each link in its own frame.
    pub fn log_robot(&self, model: &RobotModel, num_envs: usize, t: f64) {
        let bodies = std::iter::once(&model.trunk).chain(model.legs.iter().flat_map(|l| l.bodies.iter()));
        let mut entities = Vec::new();
        for env in 0..num_envs {
            for body in bodies.clone() {
                let mut e = SceneEntity {
                    timestamp: Some(stamp(t)),
                    frame_id: link_frame(env, &body.name),
                    id: link_frame(env, &body.name),
                    frame_locked: true,
                    ..Default::default()
                };
                let color = Some(Color { r: 0.25, g: 0.45, b: 0.85, a: 1.0 });
                for c in &body.collisions {
                    match &c.shape {
                        Shape::Cuboid { half_extents: h } => e.cubes.push(CubePrimitive {
                            pose: Some(pose(&c.origin)),
                            size: Some(Vector3 { x: 2.0 * h.x as f64, y: 2.0 * h.y as f64, z: 2.0 * h.z as f64 }),
                            color,
                        }),
                        Shape::Sphere { radius } => e.spheres.push(SpherePrimitive {
                            pose: Some(pose(&c.origin)),
                            size: Some(Vector3 {
                                x: 2.0 * *radius as f64,
                                y: 2.0 * *radius as f64,
                                z: 2.0 * *radius as f64,
                            }),
                            color: Some(Color { r: 0.1, g: 0.1, b: 0.1, a: 1.0 }),
                        }),
                        Shape::Capsule { radius, half_length } => {
                            let d = 2.0 * *radius as f64;
                            e.cylinders.push(CylinderPrimitive {
                                pose: Some(pose(&c.origin)),
                                size: Some(Vector3 { x: d, y: d, z: 2.0 * *half_length as f64 }),
                                bottom_scale: 1.0,
                                top_scale: 1.0,
                                color,
                            });
                            for s in [-1.0f32, 1.0] {
                                let cap = c.origin * Isometry3::translation(0.0, 0.0, s * half_length);
                                e.spheres.push(SpherePrimitive {
                                    pose: Some(pose(&cap)),
                                    size: Some(Vector3 { x: d, y: d, z: d }),
                                    color,
                                });
                            }
                        }
                    }
                }
                entities.push(e);
            }
        }
        self.scene.log_with_time(&SceneUpdate { deletions: vec![], entities }, ns(t));
    }

    /// Places each env's frame `envN` on a grid `spacing` m apart in x, so envs do not overlap.
    pub fn log_env_origins(&self, num_envs: usize, spacing: f32, t: f64) {
        let transforms = (0..num_envs)
            .map(|env| FrameTransform {
                timestamp: Some(stamp(t)),
                parent_frame_id: "world".into(),
                child_frame_id: format!("env{env}"),
                translation: Some(Vector3 { x: (env as f32 * spacing) as f64, y: 0.0, z: 0.0 }),
                rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
            })
            .collect();
        self.tf.log_with_time(&FrameTransforms { transforms }, ns(t));
    }

    /// Logs the world poses of one env's bodies at sim time `t` (names from [`body_names`]).
    pub fn log_poses(&self, env: usize, names: &[String], poses: &[Isometry3<f32>], t: f64) {
        let transforms = names
            .iter()
            .zip(poses)
            .map(|(name, iso)| {
                let p = pose(iso);
                FrameTransform {
                    timestamp: Some(stamp(t)),
                    parent_frame_id: format!("env{env}"),
                    child_frame_id: link_frame(env, name),
                    translation: p.position,
                    rotation: p.orientation,
                }
            })
            .collect();
        self.tf.log_with_time(&FrameTransforms { transforms }, ns(t));
    }

    /// Logs env `env`'s goal (its origin's frame) as a red sphere of 4 cm radius at time `t`.
    pub fn log_goal(&self, env: usize, goal: nalgebra::Vector3<f32>, t: f64) {
        let sphere = SpherePrimitive {
            pose: Some(pose(&Isometry3::translation(goal.x, goal.y, goal.z))),
            size: Some(Vector3 { x: 0.08, y: 0.08, z: 0.08 }),
            color: Some(Color { r: 0.9, g: 0.15, b: 0.1, a: 1.0 }),
        };
        let entity = SceneEntity {
            timestamp: Some(stamp(t)),
            frame_id: format!("env{env}"),
            id: format!("env{env}/goal"),
            spheres: vec![sphere],
            ..Default::default()
        };
        self.scene.log_with_time(&SceneUpdate { deletions: vec![], entities: vec![entity] }, ns(t));
    }

    /// Logs a JSON value on `topic`, whose channel is created with `schema` (a jsonschema) on first use.
    pub fn log_json(&mut self, topic: &str, schema: &serde_json::Value, value: &serde_json::Value, t: f64) {
        let ctx = &self.ctx;
        let ch = self.json.entry(topic.to_string()).or_insert_with(|| {
            ctx.channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(topic.trim_start_matches('/'), "jsonschema", schema.to_string().into_bytes()))
                .build_raw()
                .expect("a fresh topic name")
        });
        let bytes = serde_json::to_vec(value).expect("JSON values serialise");
        ch.log_with_meta(&bytes, foxglove::PartialMetadata::with_log_time(ns(t)));
    }

    /// Logs a line of text at info level (or warning) on [`TOPIC_LOG`].
    pub fn log_text(&self, message: &str, warning: bool, t: f64) {
        let level =
            if warning { foxglove::messages::log::Level::Warning } else { foxglove::messages::log::Level::Info };
        let msg = Log {
            timestamp: Some(stamp(t)),
            level: level as i32,
            message: message.to_string(),
            name: "alam".into(),
            file: String::new(),
            line: 0,
        };
        self.text.log_with_time(&msg, ns(t));
    }

    /// Writes an MCAP metadata record.
    pub fn metadata(&self, name: &str, entries: BTreeMap<String, String>) -> Result<(), LogError> {
        self.handle
            .write_metadata(name, entries)
            .map_err(|source| LogError::Mcap { path: self.partial.clone(), source })
    }

    /// Closes the current chunk and writes it out, so a reader of the `.partial` file (a viewer
    /// watching a run) sees everything logged so far.
    pub fn flush(&self) -> Result<(), LogError> {
        self.handle.flush().map_err(|source| LogError::Mcap { path: self.partial.clone(), source })
    }

    /// Closes the file and moves it to its final name.
    pub fn finish(self) -> Result<PathBuf, LogError> {
        let Self { handle, partial, path, .. } = self;
        let writer = handle.close().map_err(|source| LogError::Mcap { path: partial.clone(), source })?;
        let file = writer.into_inner().map_err(|e| LogError::Io { path: partial.clone(), source: e.into_error() })?;
        file.sync_all().map_err(|source| LogError::Io { path: partial.clone(), source })?;
        std::fs::rename(&partial, &path).map_err(|source| LogError::Io { path: path.clone(), source })?;
        Ok(path)
    }
}

/// `path` with `.partial` appended: where [`McapLog`] writes until it finishes.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    PathBuf::from(partial)
}

/// Finishes the log a killed process left at `partial_path(path)` into a valid MCAP at `path`
/// (with its summary), then deletes the partial file. Keeps its records up to its last whole
/// chunk, and of those the ones before the first message for which `stop(topic, data)` holds
/// (e.g. the first iteration after the checkpoint a resume goes on from). Returns the messages kept.
pub fn recover_partial(path: &Path, mut stop: impl FnMut(&str, &[u8]) -> bool) -> Result<usize, LogError> {
    use mcap::records::{MessageHeader, Record};
    let partial = partial_path(path);
    let read = |why: String| LogError::Read { path: partial.clone(), why };
    let bytes = std::fs::read(&partial).map_err(|e| read(e.to_string()))?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".recovering");
    let tmp = PathBuf::from(tmp);
    let write = |e: mcap::McapError| LogError::Read { path: tmp.clone(), why: e.to_string() };
    let file = File::create(&tmp).map_err(|source| LogError::Io { path: tmp.clone(), source })?;
    let mut out = mcap::Writer::new(BufWriter::new(file)).map_err(write)?;
    let (mut schemas, mut channels) = (BTreeMap::new(), BTreeMap::new());
    let mut kept = 0;
    // A killed writer leaves its last chunk cut off: the records end at the first error.
    for record in mcap::read::ChunkFlattener::new(&bytes).map_err(|e| read(e.to_string()))?.map_while(Result::ok) {
        match record {
            Record::Schema { header, data } if !schemas.contains_key(&header.id) => {
                schemas.insert(header.id, out.add_schema(&header.name, &header.encoding, &data).map_err(write)?);
            }
            Record::Channel(c) if !channels.contains_key(&c.id) => {
                let schema = if c.schema_id == 0 { 0 } else { schemas.get(&c.schema_id).copied().unwrap_or(0) };
                channels.insert(
                    c.id,
                    (out.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata).map_err(write)?, c.topic),
                );
            }
            Record::Message { header, data } => {
                let Some((id, topic)) = channels.get(&header.channel_id) else { continue };
                if stop(topic, &data) {
                    break;
                }
                out.write_to_known_channel(&MessageHeader { channel_id: *id, ..header }, &data).map_err(write)?;
                kept += 1;
            }
            Record::Metadata(m) => out.write_metadata(&m).map_err(write)?,
            _ => {}
        }
    }
    out.finish().map_err(write)?;
    let file = out.into_inner().into_inner().map_err(|e| LogError::Io { path: tmp.clone(), source: e.into_error() })?;
    file.sync_all().map_err(|source| LogError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| LogError::Io { path: path.to_path_buf(), source })?;
    std::fs::remove_file(&partial).map_err(|source| LogError::Io { path: partial.clone(), source })?;
    Ok(kept)
}

/// The JSON records on `topic` of an MCAP file, finished or still being written (a
/// `.partial` file reads up to its last flushed chunk), in the order they were logged.
pub fn read_json_records(path: &Path, topic: &str) -> Result<Vec<serde_json::Value>, LogError> {
    let io = |why: String| LogError::Read { path: path.to_path_buf(), why };
    let bytes = std::fs::read(path).map_err(|e| io(e.to_string()))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| io(e.to_string()))?;
    let mut out = Vec::new();
    for m in stream.map_while(Result::ok) {
        if m.channel.topic == topic && m.channel.message_encoding == "json" {
            out.push(serde_json::from_slice(&m.data).map_err(|e| io(format!("{topic}: {e}")))?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The JSON messages a reader gets from a (possibly unfinished) MCAP file.
    fn json_messages(path: &Path) -> Vec<serde_json::Value> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map_while(Result::ok)
            .filter(|m| m.channel.message_encoding == "json")
            .map(|m| serde_json::from_slice(&m.data).unwrap())
            .collect()
    }

    #[test]
    fn a_flushed_partial_log_reads_back_up_to_the_flush() {
        let dir = std::env::temp_dir().join(format!("alam-log-flush-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("train.mcap");
        let mut log = McapLog::create(&path).unwrap();
        let schema = serde_json::json!({"type": "object"});
        for i in 0..3 {
            log.log_json("/train/test", &schema, &serde_json::json!({ "iteration": i }), i as f64);
        }
        log.flush().unwrap();
        log.log_json("/train/test", &schema, &serde_json::json!({ "iteration": 3 }), 3.0);
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let seen = json_messages(Path::new(&partial));
        assert_eq!(seen.len(), 3, "{seen:?}");
        assert_eq!(seen[2]["iteration"], 2);
        log.finish().unwrap();
        assert_eq!(json_messages(&path).len(), 4);
        let records = read_json_records(&path, "/train/test").unwrap();
        assert_eq!(records.iter().map(|r| r["iteration"].as_i64().unwrap()).collect::<Vec<_>>(), [0, 1, 2, 3]);
        assert!(read_json_records(&path, "/train/other").unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
