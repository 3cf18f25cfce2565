//! The Foxglove view channels of the pipeline's samples: which topics exist, with which schema
//! and message encoding, and which view messages a sample turns into. The MCAP writer and the
//! live viewer (`mimic-live`) both use this, so a recording and a live session carry the same
//! channels under the same names.

use foxglove::Encode;
use mimic_common::config::ImageEncoding;
use mimic_common::{HandLandmarks, PoseLandmarks};

use crate::views;
use crate::AnySample;

/// Foxglove view channels.
pub mod topics {
    pub const IMAGE: &str = "/camera/image";
    pub const POSE_ANNOTATIONS: &str = "/pose/annotations";
    pub const HANDS_ANNOTATIONS: &str = "/hands/annotations";
    pub const POSE_SCENE: &str = "/pose/skeleton";
    /// The hands' 3D landmarks, each hand placed at the pose's wrist of the same frame.
    pub const HANDS_SCENE: &str = "/hands/skeleton";
    /// NICO's arm chains at the servos' present positions (forward kinematics).
    pub const ROBOT_TRANSFORMS: &str = "/robot/transforms";
    pub const ROBOT_SCENE: &str = "/robot/skeleton";
    pub const ANGLES: &str = "/angles";
    pub const GOALS: &str = "/goals";
    pub const ROBOT_STATE: &str = "/robot_state";
}

/// What failed turning a sample into its view messages (or declaring a view channel); the
/// encoder's own error is the source.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error("no schema for {topic}")]
    NoSchema { topic: &'static str },
    #[error("encoding {topic}: {source}")]
    Encode { topic: &'static str, source: prost::EncodeError },
    #[error("{topic}: {source}")]
    Json { topic: &'static str, source: serde_json::Error },
}

/// One view channel: its topic, message encoding (`protobuf`, `json`) and schema.
#[derive(Debug, Clone)]
pub struct ViewChannel {
    pub topic: &'static str,
    pub message_encoding: String,
    pub schema: foxglove::Schema,
}

fn foxglove_channel<M: Encode>(topic: &'static str) -> Result<ViewChannel, ViewError> {
    let schema = M::get_schema().ok_or(ViewError::NoSchema { topic })?;
    Ok(ViewChannel { topic, message_encoding: M::get_message_encoding(), schema })
}

/// A JSON channel whose schema is `schema` (its `title` names it).
pub fn json_channel(topic: &'static str, schema: &serde_json::Value) -> Result<ViewChannel, ViewError> {
    let title = schema["title"].as_str().unwrap_or(topic).to_string();
    let bytes = serde_json::to_vec(schema).map_err(|source| ViewError::Json { topic, source })?;
    Ok(ViewChannel {
        topic,
        message_encoding: "json".into(),
        schema: foxglove::Schema::new(title, "jsonschema", bytes),
    })
}

/// Every view channel, the image as `image` says (JPEG: `foxglove.CompressedImage`, raw:
/// `foxglove.RawImage`).
pub fn view_channels(image: ImageEncoding) -> Result<Vec<ViewChannel>, ViewError> {
    use foxglove::messages::{CompressedImage, FrameTransforms, ImageAnnotations, RawImage, SceneUpdate};
    Ok(vec![
        match image {
            ImageEncoding::Jpeg => foxglove_channel::<CompressedImage>(topics::IMAGE)?,
            ImageEncoding::Raw => foxglove_channel::<RawImage>(topics::IMAGE)?,
        },
        foxglove_channel::<ImageAnnotations>(topics::POSE_ANNOTATIONS)?,
        foxglove_channel::<ImageAnnotations>(topics::HANDS_ANNOTATIONS)?,
        foxglove_channel::<SceneUpdate>(topics::POSE_SCENE)?,
        foxglove_channel::<SceneUpdate>(topics::HANDS_SCENE)?,
        foxglove_channel::<SceneUpdate>(topics::ROBOT_SCENE)?,
        foxglove_channel::<FrameTransforms>(topics::ROBOT_TRANSFORMS)?,
        json_channel(topics::ANGLES, &views::angles_schema())?,
        json_channel(topics::GOALS, &views::goals_schema())?,
        json_channel(topics::ROBOT_STATE, &views::robot_state_schema())?,
    ])
}

/// One encoded view message: its channel, its log time (the sample's publish stamp) and bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewMessage {
    pub topic: &'static str,
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

fn encoded<M: Encode<Error = prost::EncodeError>>(
    topic: &'static str,
    log_time_ns: u64,
    msg: &M,
) -> Result<ViewMessage, ViewError> {
    let mut data = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    msg.encode(&mut data).map_err(|source| ViewError::Encode { topic, source })?;
    Ok(ViewMessage { topic, log_time_ns, data })
}

fn json(topic: &'static str, log_time_ns: u64, v: &serde_json::Value) -> Result<ViewMessage, ViewError> {
    let data = serde_json::to_vec(v).map_err(|source| ViewError::Json { topic, source })?;
    Ok(ViewMessage { topic, log_time_ns, data })
}

/// Turns samples (all but frames, whose images are encoded by the caller) into view messages.
/// It keeps the latest pose and the hands still waiting for their frame's pose: the 3D hands
/// are anchored at the pose's wrists, and either sample may come first.
#[derive(Default)]
pub struct SampleViews {
    last_pose: Option<Box<PoseLandmarks>>,
    pending_hands: Option<Box<HandLandmarks>>,
}

impl SampleViews {
    /// Appends the view messages of `sample` on the topics `wanted` accepts to `out` (a viewer
    /// skips the encoding of topics nobody watches; the pose/hands pairing is kept either way).
    pub fn views(
        &mut self,
        sample: &AnySample,
        wanted: &dyn Fn(&'static str) -> bool,
        out: &mut Vec<ViewMessage>,
    ) -> Result<(), ViewError> {
        let log_time = sample.meta().published_ns;
        match sample {
            AnySample::Pose(p) => {
                if wanted(topics::POSE_ANNOTATIONS) {
                    out.push(encoded(topics::POSE_ANNOTATIONS, log_time, &views::image_annotations(Some(p), None))?);
                }
                if wanted(topics::POSE_SCENE) {
                    out.push(encoded(topics::POSE_SCENE, log_time, &views::pose_scene(p))?);
                }
                if let Some(h) = self.pending_hands.take_if(|h| h.meta.frame_id == p.meta.frame_id) {
                    if wanted(topics::HANDS_SCENE) {
                        out.push(encoded(topics::HANDS_SCENE, h.meta.published_ns, &views::hands_scene(p, &h))?);
                    }
                }
                self.last_pose = Some(Box::new(*p));
            }
            AnySample::Hands(h) => {
                if wanted(topics::HANDS_ANNOTATIONS) {
                    out.push(encoded(topics::HANDS_ANNOTATIONS, log_time, &views::image_annotations(None, Some(h)))?);
                }
                match self.last_pose.as_ref().filter(|p| p.meta.frame_id == h.meta.frame_id) {
                    Some(p) => {
                        if wanted(topics::HANDS_SCENE) {
                            out.push(encoded(topics::HANDS_SCENE, log_time, &views::hands_scene(p, h))?);
                        }
                    }
                    None => self.pending_hands = Some(Box::new(*h)),
                }
            }
            AnySample::Angles(a) if wanted(topics::ANGLES) => {
                out.push(json(topics::ANGLES, log_time, &views::angles_json(a))?)
            }
            AnySample::Goals(g) if wanted(topics::GOALS) => {
                out.push(json(topics::GOALS, log_time, &views::goals_json(g))?)
            }
            AnySample::RobotState(s) => {
                if wanted(topics::ROBOT_STATE) {
                    out.push(json(topics::ROBOT_STATE, log_time, &views::robot_state_json(s))?);
                }
                if wanted(topics::ROBOT_TRANSFORMS) {
                    out.push(encoded(topics::ROBOT_TRANSFORMS, log_time, &views::robot_transforms(s))?);
                }
                if wanted(topics::ROBOT_SCENE) {
                    out.push(encoded(topics::ROBOT_SCENE, log_time, &views::robot_scene(s))?);
                }
            }
            _ => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_view_channel_has_a_schema_and_hands_wait_for_their_pose() {
        let channels = view_channels(ImageEncoding::Jpeg).unwrap();
        assert_eq!(channels.len(), 10);
        assert_eq!(channels[0].schema.name, "foxglove.CompressedImage");
        assert!(channels.iter().all(|c| !c.schema.data.is_empty()));

        let mut views = SampleViews::default();
        let mut out = Vec::new();
        let mut hands = HandLandmarks::default();
        hands.meta.frame_id = 4;
        views.views(&AnySample::Hands(hands), &|_| true, &mut out).unwrap();
        assert_eq!(out.iter().map(|m| m.topic).collect::<Vec<_>>(), [topics::HANDS_ANNOTATIONS]);
        let mut pose = PoseLandmarks::default();
        pose.meta.frame_id = 4;
        out.clear();
        views.views(&AnySample::Pose(pose), &|t| t != topics::POSE_SCENE, &mut out).unwrap();
        assert_eq!(out.iter().map(|m| m.topic).collect::<Vec<_>>(), [topics::POSE_ANNOTATIONS, topics::HANDS_SCENE]);
    }
}
