//! The transport between nodes of one process and between threads acting as processes: samples
//! and frames travel, wake the waiter, respect the delivery policy and stay within their domain.

use std::time::Duration;

use mimic_common::config::{parse_toml, PipelineConfig};
use mimic_common::{ArmAngles, FrameHeader, PixelFormat, PoseLandmarks};
use mimic_transport::{Delivery, Transport, TransportError, Waiter, Wake};

fn test_config(tag: &str) -> PipelineConfig {
    let text =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/pipeline.toml"))
            .unwrap();
    let mut cfg: PipelineConfig = parse_toml(&text, std::path::Path::new("pipeline.toml")).unwrap();
    cfg.ipc.domain = format!("t{}_{tag}", std::process::id());
    cfg.capture.max_frame_bytes = 64 * 48 * 3;
    cfg
}

#[test]
fn samples_travel_between_nodes_and_wake_the_waiter() {
    let cfg = test_config("s");
    let a = Transport::open(&cfg, "pub").unwrap();
    let b = Transport::open(&cfg, "sub").unwrap();
    let sub = b.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, 4).unwrap();
    let publisher = a.sample_publisher::<PoseLandmarks>(&cfg.topics.pose).unwrap();
    assert_eq!(publisher.subscriber_count(), 1);

    let waiter = Waiter::new().unwrap();
    let _guard = waiter.attach(sub.listener()).unwrap();
    assert_eq!(waiter.wait(Duration::from_millis(20)).unwrap(), Wake::Timeout);

    let mut pose = PoseLandmarks::default();
    pose.meta.frame_id = 41;
    pose.person_present = 1;
    let stamp = publisher.publish(&pose).unwrap();
    assert_eq!(waiter.wait(Duration::from_secs(5)).unwrap(), Wake::Notified);
    sub.clear_notifications().unwrap();
    let got = sub.receive().unwrap().expect("sample");
    assert_eq!(got.meta.frame_id, 41);
    assert_eq!(got.meta.published_ns, stamp);
    assert!(sub.receive().unwrap().is_none());
}

#[test]
fn wait_for_sees_queued_samples_and_loses_no_wake_up() {
    let cfg = test_config("w");
    let t = Transport::open(&cfg, "waitfor").unwrap();
    let sub = t.sample_subscriber::<ArmAngles>(&cfg.topics.angles, 4).unwrap();
    let publisher = t.sample_publisher::<ArmAngles>(&cfg.topics.angles).unwrap();
    let waiter = Waiter::new().unwrap();
    let _guard = waiter.attach(sub.listener()).unwrap();
    let short = Duration::from_millis(20);
    assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Timeout);

    // Two queued, one taken: the second is still reported although its wake-up was consumed.
    publisher.publish(&ArmAngles::default()).unwrap();
    publisher.publish(&ArmAngles::default()).unwrap();
    assert_eq!(waiter.wait_for(&[&sub], Duration::from_secs(5)).unwrap(), Wake::Notified);
    assert!(sub.receive().unwrap().is_some());
    assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Notified);
    assert!(sub.receive().unwrap().is_some());
    // Drained and wake-ups consumed: no spurious wake (a spinning loop would show here).
    assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Timeout);
    // A sample published after the check wakes the next wait.
    publisher.publish(&ArmAngles::default()).unwrap();
    assert_eq!(waiter.wait(Duration::from_secs(5)).unwrap(), Wake::Notified);
    assert!(sub.receive().unwrap().is_some());
}

/// A subscriber with a queue of 2 that starts reading only after the publisher is done:
/// the live publisher's extra samples are lost, the waiting publisher loses none.
#[test]
fn wait_when_full_delivers_every_sample_to_a_slow_subscriber() {
    for (delivery, tag) in
        [(Delivery::DropWhenFull, "dd"), (Delivery::WaitWhenFull { stall_timeout: Duration::from_secs(10) }, "dw")]
    {
        let cfg = test_config(tag);
        let sub_transport = Transport::open(&cfg, "slow").unwrap();
        let sub = sub_transport.sample_subscriber::<ArmAngles>(&cfg.topics.angles, 2).unwrap();
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        // The publisher stays until the reader is done: its samples die with it.
        let (exit_tx, exit_rx) = std::sync::mpsc::channel::<()>();
        // iceoryx2 connects lazily: the subscriber attaches to a new publisher's queue when it
        // next looks at its own, and until then a full queue cannot hold the publisher back
        // (what `SamplePublisher::wake_subscribers` is for). The reader looks once after the
        // publisher exists, as `mimic replay`'s subscribers do on its wake-up.
        let (created_tx, created_rx) = std::sync::mpsc::channel::<()>();
        let (attached_tx, attached_rx) = std::sync::mpsc::channel::<()>();
        let pub_cfg = cfg.clone();
        let publisher_thread = std::thread::spawn(move || {
            let t = Transport::open(&pub_cfg, "fast").unwrap();
            let p = t.sample_publisher_with::<ArmAngles>(&pub_cfg.topics.angles, delivery).unwrap();
            p.wake_subscribers().unwrap();
            created_tx.send(()).unwrap();
            attached_rx.recv_timeout(Duration::from_secs(20)).unwrap();
            for id in 0..20 {
                let mut a = ArmAngles::default();
                a.meta.frame_id = id;
                p.publish(&a).unwrap();
            }
            done_tx.send(()).unwrap();
            let _ = exit_rx.recv_timeout(Duration::from_secs(20));
        });
        created_rx.recv_timeout(Duration::from_secs(20)).unwrap();
        assert!(sub.receive().unwrap().is_none(), "nothing published yet");
        attached_tx.send(()).unwrap();
        let mut ids = Vec::new();
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        if delivery == Delivery::DropWhenFull {
            done_rx.recv_timeout(Duration::from_secs(20)).unwrap();
        }
        while ids.len() < 20 && std::time::Instant::now() < deadline {
            match sub.receive().unwrap() {
                Some(a) => ids.push(a.meta.frame_id),
                None if done_rx.try_recv().is_ok() || delivery == Delivery::DropWhenFull => {
                    if sub.receive().unwrap().is_none() {
                        break;
                    }
                }
                None => std::thread::sleep(Duration::from_millis(2)),
            }
        }
        while let Some(a) = sub.receive().unwrap() {
            ids.push(a.meta.frame_id);
        }
        exit_tx.send(()).unwrap();
        publisher_thread.join().unwrap();
        match delivery {
            Delivery::DropWhenFull => assert_eq!(ids, vec![0, 1], "the live publisher drops beyond the queue"),
            Delivery::WaitWhenFull { .. } => assert_eq!(ids, (0..20).collect::<Vec<_>>()),
        }
    }
}

#[test]
fn domains_are_isolated() {
    let cfg_a = test_config("ia");
    let cfg_b = test_config("ib");
    let a = Transport::open(&cfg_a, "a").unwrap();
    let b = Transport::open(&cfg_b, "b").unwrap();
    let sub_b = b.sample_subscriber::<ArmAngles>(&cfg_b.topics.angles, 4).unwrap();
    let pub_a = a.sample_publisher::<ArmAngles>(&cfg_a.topics.angles).unwrap();
    assert_eq!(pub_a.subscriber_count(), 0);
    pub_a.publish(&ArmAngles::default()).unwrap();
    assert!(sub_b.receive_timeout(Duration::from_millis(50)).unwrap().is_none());
}

#[test]
fn frames_are_written_in_place_with_header() {
    let cfg = test_config("f");
    let t = Transport::open(&cfg, "frames").unwrap();
    let sub = t.frame_subscriber(2).unwrap();
    let publisher = t.frame_publisher(cfg.capture.max_frame_bytes).unwrap();
    let header = FrameHeader {
        frame_id: 3,
        capture_ns: 99,
        width: 64,
        height: 48,
        stride: 64 * 3,
        pixel_format: PixelFormat::Rgb8 as u32,
        end_of_stream: 1,
        ..FrameHeader::default()
    };
    let sent = publisher
        .publish_with(header, |px| {
            for (i, b) in px.iter_mut().enumerate() {
                *b = (i % 251) as u8;
            }
            Ok::<(), ()>(())
        })
        .unwrap()
        .unwrap();
    let frame = sub.receive().unwrap().expect("frame");
    assert_eq!(*frame.user_header(), sent);
    assert_eq!(frame.payload().len(), 64 * 48 * 3);
    assert!(frame.payload().iter().enumerate().all(|(i, b)| *b == (i % 251) as u8));
    drop(frame);

    // A failing fill sends nothing; an oversized frame is a clear error.
    assert_eq!(publisher.publish_with(header, |_| Err("decode failed")).unwrap(), Err("decode failed"));
    assert!(sub.receive().unwrap().is_none());
    let big = FrameHeader { height: 4800, ..header };
    assert!(matches!(publisher.publish_with(big, |_| Ok::<(), ()>(())), Err(TransportError::FrameTooLarge { .. })));
}
