//! The Foxglove layout shipped in the repository (foxglove/agvd-layout.json) names only channels and
//! fields that agvd publishes: every plot path `/topic.field`, the image and annotation topics, the log
//! topic and the frames the 3D panel follows exist in the schemas agvd advertises and records.

use agvd::telemetry::recording::Topic;
use prost::Message as _;
use prost_types::FileDescriptorSet;

/// The field names of `topic`'s message.
fn fields(topic: Topic) -> Vec<String> {
    let s = topic.schema();
    let set = FileDescriptorSet::decode(s.data.as_slice()).unwrap();
    let short = s.name.rsplit('.').next().unwrap();
    set.file
        .iter()
        .flat_map(|f| &f.message_type)
        .find(|m| m.name() == short)
        .unwrap()
        .field
        .iter()
        .map(|f| f.name().to_string())
        .collect()
}

fn topic(name: &str) -> Topic {
    Topic::from_name(name).unwrap_or_else(|| panic!("the layout names `{name}`, no agvd channel"))
}

#[test]
fn the_layout_names_only_published_channels_and_fields() {
    let text = std::fs::read_to_string("foxglove/agvd-layout.json").unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let mut plotted = 0;
    for (id, cfg) in panels {
        if id.starts_with("Plot!") {
            for p in cfg["paths"].as_array().unwrap() {
                let path = p["value"].as_str().unwrap();
                let (t, f) = path.split_once('.').unwrap();
                assert!(fields(topic(t)).iter().any(|x| x == f), "{id}: {path}");
                plotted += 1;
            }
        }
    }
    assert!(plotted >= 10, "{plotted} plotted paths");
    let image = &panels["Image!agvdcamera"]["imageMode"];
    assert_eq!(topic(image["imageTopic"].as_str().unwrap()), Topic::Camera);
    for (t, _) in image["annotations"].as_object().unwrap() {
        assert_eq!(topic(t), Topic::Annotations);
    }
    let log = panels["RosOut!agvdlog"]["topicToRender"].as_str().unwrap();
    assert_eq!(topic(log), Topic::Log);
    let scene = &panels["3D!agvdcorridor"];
    assert_eq!(
        scene["followTf"],
        agvd::telemetry::recording::ticks::ROBOT_FRAME
    );
    let shown: Vec<Topic> = scene["topics"]
        .as_object()
        .unwrap()
        .keys()
        .map(|t| topic(t))
        .collect();
    assert_eq!(shown, [Topic::Scene, Topic::Transform]);
}
