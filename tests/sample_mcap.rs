//! The committed sample's MCAP files read back with the `mcap` crate, with the topics and
//! message schemas `schemas/README.md` documents, in both encodings.

mod common;
use common::*;

use emgpipe_io::msgs::{decode, EmgBatch, Float64MultiArray, JointState, MessageEncoding};

fn check(path: &std::path::Path, encoding: MessageEncoding) {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    assert!(
        !summary.chunk_indexes.is_empty(),
        "{}: no chunk index",
        path.display()
    );
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    let mut topics: Vec<(String, String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().expect("every channel has a schema");
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                schema.name.clone(),
                schema.encoding.clone(),
            )
        })
        .collect();
    topics.sort();
    let (m, s) = (
        encoding.message_encoding().to_string(),
        encoding.schema_encoding().to_string(),
    );
    assert_eq!(
        topics,
        vec![
            (
                "/emg/raw".into(),
                m.clone(),
                "emgpipe_msgs/msg/EmgBatch".into(),
                s.clone()
            ),
            (
                "/exo/command".into(),
                m.clone(),
                "std_msgs/msg/Float64MultiArray".into(),
                s.clone()
            ),
            (
                "/joint_states".into(),
                m,
                "sensor_msgs/msg/JointState".into(),
                s
            ),
        ]
    );
    let (mut emg, mut joints, mut commands) = (0, 0, 0);
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        match message.channel.topic.as_str() {
            "/emg/raw" => {
                let b: EmgBatch = decode(&message.data, encoding).unwrap();
                assert_eq!(
                    b.channel_names,
                    ["emg_rf", "emg_vm", "emg_vl", "emg_bf", "emg_sm", "emg_st"]
                );
                assert_eq!(b.sample_rate_hz, 2000.0);
                assert_eq!(b.counts.len() % 6, 0);
                emg += b.samples();
            }
            "/joint_states" => {
                let j: JointState = decode(&message.data, encoding).unwrap();
                assert_eq!(j.name, ["knee", "exo_motor", "exo_spring"]);
                assert_eq!(j.position.len(), 3);
                joints += 1;
            }
            "/exo/command" => {
                let c: Float64MultiArray = decode(&message.data, encoding).unwrap();
                assert_eq!(c.data.len(), 2);
                commands += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    // About 2 EMG samples per encoder sample, a few dropped of each.
    assert!(joints > 1000 && commands > 10);
    let ratio = emg as f64 / joints as f64;
    assert!(
        (ratio - 2.0).abs() < 0.1,
        "EMG/encoder sample ratio {ratio}"
    );
}

#[test]
fn cdr_subject_reads_back() {
    check(
        &repo_root().join("datasets/sample/S01/T02.mcap"),
        MessageEncoding::Cdr,
    );
    check(
        &repo_root().join("datasets/sample/S01/MVC_EXT.mcap"),
        MessageEncoding::Cdr,
    );
}

#[test]
fn json_subject_reads_back() {
    check(
        &repo_root().join("datasets/sample/S02/T31.mcap"),
        MessageEncoding::Json,
    );
}
