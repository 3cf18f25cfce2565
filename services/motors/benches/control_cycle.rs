//! One control cycle on the emulator at 1 Mbps: sync-write of the twelve goals + reading all
//! twelve states back (Protocol 2.0: one Sync Read; 1.0: twelve Reads), through the real
//! driver and pty. `wire` variants make the emulator hold each answer for its bytes' time on a
//! real 1 Mbps wire (request + reply, 10 bits per byte), approximating a real bus (USB adapter
//! latency is not modelled). Achievable control rate = 1 / time per cycle.
//!
//! cargo bench -p mimic-motors --bench control_cycle

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use mimic_common::clock::monotonic_ns;
use mimic_common::MotorGoals;
use mimic_motors::emulator::{Emulator, EmulatorConfig};
use mimic_motors::{MotorController, MotorsConfig};
use mimic_nico::{NicoConfig, Protocol};

fn controller(protocol: Protocol, wire: bool) -> MotorController {
    let mut nico = NicoConfig::load_default().expect("config/nico.toml");
    nico.bus.protocol = protocol;
    nico.bus.baud = 1_000_000;
    let mut emu_cfg = EmulatorConfig::from_nico(&nico);
    emu_cfg.model_wire_time = wire;
    let emu = Emulator::start(emu_cfg).expect("emulator");
    let port = emu.port_path().to_path_buf();
    // A long reply timeout: on a loaded host a stalled emulator thread must show up as a slow
    // cycle, not as a timeout that puts servos into the 1 s retry back-off (fast, empty cycles).
    let cfg =
        MotorsConfig { simulate: false, state_read_period_ms: 0, reply_timeout_ms: 500, ..MotorsConfig::default() };
    MotorController::open_port(&nico, &cfg, &port, Some(emu)).expect("open")
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("control_cycle_12_servos_1mbps");
    group.sample_size(30).measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1));
    for (protocol, name) in
        [(Protocol::V2, "protocol2_sync_write_sync_read"), (Protocol::V1, "protocol1_sync_write_12_reads")]
    {
        for wire in [false, true] {
            let mut ctl = controller(protocol, wire);
            let mut goals = MotorGoals::default();
            for g in goals.goals.iter_mut() {
                g.fresh = 1;
            }
            let mut k = 0u64;
            let mut missed = 0u64;
            let id = format!("{name}{}", if wire { "_wire_time" } else { "_pty" });
            group.bench_function(&id, |b| {
                b.iter(|| {
                    k += 1;
                    // A slowly changing goal so every cycle writes new positions.
                    for g in goals.goals.iter_mut() {
                        g.goal_deg = ((k % 200) as f32 - 100.0) * 0.1;
                    }
                    let now = monotonic_ns();
                    ctl.submit_goals(&goals, now);
                    let state = ctl.step(now).expect("cycle");
                    // A reply can miss its 34 ms timeout on a loaded machine: count, don't abort.
                    missed += state.servos.iter().filter(|s| s.fresh == 0).count() as u64;
                    state
                })
            });
            eprintln!("{id}: {k} cycles, {missed} servo states not read back");
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
