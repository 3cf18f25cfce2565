//! Per-frame cost of the geometry: reconstruction of both arms (hands substituted) plus the
//! mapping onto NICO's twelve servos. The paper spent 1.12 ms on this step; the target is <= 2 us.
//!
//! Measured twice: criterion's wall clock, and this thread's CPU time (CLOCK_THREAD_CPUTIME_ID),
//! which other processes on a shared, oversubscribed machine do not inflate.

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mimic_nico::NicoConfig;
use mimic_reconstruct::forward::{synthesize, ArmTarget, BodyModel, Placement};
use mimic_reconstruct::{reconstruct, GoalMapper, LandmarkSource, ReconstructOptions};
use std::hint::black_box;

fn frame_bench<M: Measurement + 'static>(c: &mut Criterion<M>, clock: &str) {
    let left = ArmTarget::new(80.0, 150.0, 120.0, 60.0, 200.0);
    let right = ArmTarget::new(100.0, 170.0, 95.0, 120.0, 170.0);
    let frame = synthesize(&left, &right, &BodyModel::default(), &Placement { yaw_deg: 25.0, ..Default::default() })
        .expect("reachable pose");
    let nico = NicoConfig::load_default().expect("config/nico.toml");
    let mut mapper = GoalMapper::new(&nico).expect("all joints");

    let variants = [
        (
            "paper",
            "image",
            ReconstructOptions { landmark_source: LandmarkSource::Image, ..ReconstructOptions::paper() },
        ),
        (
            "paper",
            "world",
            ReconstructOptions { landmark_source: LandmarkSource::World, ..ReconstructOptions::paper() },
        ),
        ("improved (default)", "image", ReconstructOptions::default()),
    ];
    for (method, name, opts) in variants {
        c.bench_function(&format!("{clock}: {method} reconstruct + map, both arms, hands, {name} landmarks"), |b| {
            b.iter(|| {
                let angles = reconstruct(black_box(&frame.pose), Some(black_box(&frame.hands)), &opts);
                black_box(mapper.map(&angles))
            })
        });
    }
    // The improved method's costlier ingredient against one lift: the default's second lift
    // (shoulder pitch from the bilateral lift).
    use mimic_reconstruct::improved::{reconstruct_with, Ingredients};
    let opts = ReconstructOptions::default();
    let ing = Ingredients { pitch_bilateral_lift: false, ..Default::default() };
    c.bench_function(
        &format!("{clock}: improved, pitch from the same lift, reconstruct + map, image landmarks"),
        |b| {
            b.iter(|| {
                let angles = reconstruct_with(black_box(&frame.pose), Some(black_box(&frame.hands)), &opts, &ing);
                black_box(mapper.map(&angles))
            })
        },
    );
    let opts = ReconstructOptions::paper();
    c.bench_function(&format!("{clock}: paper reconstruct only, both arms, hands, image landmarks"), |b| {
        b.iter(|| reconstruct(black_box(&frame.pose), Some(black_box(&frame.hands)), &opts))
    });
}

fn wall(c: &mut Criterion) {
    frame_bench(c, "wall");
}

/// CPU time of the calling thread, ns.
struct ThreadCpuTime;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; the thread CPU clock exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NanosFormatter
    }
}

struct NanosFormatter;

impl ValueFormatter for NanosFormatter {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        let (div, unit) = match typical_ns {
            t if t < 1e3 => (1.0, "ns"),
            t if t < 1e6 => (1e3, "us"),
            t if t < 1e9 => (1e6, "ms"),
            _ => (1e9, "s"),
        };
        values.iter_mut().for_each(|v| *v /= div);
        unit
    }
    fn scale_throughputs(&self, _typical: f64, _throughput: &Throughput, _values: &mut [f64]) -> &'static str {
        "ns"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    frame_bench(c, "thread cpu");
}

criterion_group!(wall_clock, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_clock, cpu_time);
