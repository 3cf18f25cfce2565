//! `mimic servo-sim`: a simulated NICO servo bus on a pseudo-terminal, as its own process.
//! Creates a pty, symlinks it at `--link` (by default `bus.port` of the NICO config), serves every servo of the config (changed as the flags
//! say: servos absent, extra, of another model, at another baud rate, starting elsewhere, moved by
//! a hand, faulty) until SIGINT or SIGTERM, then removes the link. While it runs, lines on its
//! standard input change it (`fault ID=KIND`, `clear ID`, `move ID=TICKS`, `state`): the control
//! a test harness (or a person at a terminal) uses. Logic: `mimic_motors::emulator`.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use mimic_motors::emulator::{Emulator, EmulatorConfig, Fault, ServoSpec};
use mimic_nico::{NicoConfig, Protocol, ServoModel};

#[derive(clap::Args)]
pub struct Args {
    /// Protocol the servos speak [default: bus.protocol of the NICO config].
    #[arg(long, value_parser = ["1.0", "2.0"])]
    protocol: Option<String>,
    /// Baud rate the servos listen at; clients at another rate get no answer [default: bus.baud
    /// of the NICO config].
    #[arg(long)]
    baud: Option<u32>,
    /// NICO config with the servos to emulate [default: the user's calibrated nico.toml if it
    /// exists, else config/nico.toml].
    #[arg(long, alias = "config")]
    nico_config: Option<PathBuf>,
    /// Where to symlink the pseudo-terminal (an existing file that is not a link is left alone)
    /// [default: bus.port of the NICO config, where the motors service looks].
    #[arg(long)]
    link: Option<PathBuf>,
    /// Delay each answer by its time on a real wire at the baud rate.
    #[arg(long)]
    wire_time: bool,
    /// Inject a fault: ID=no-reply | ID=checksum | ID=hw:BITS (combine kinds with commas); repeatable.
    #[arg(long = "fault")]
    faults: Vec<String>,
    /// Leave this configured servo off the bus; repeatable.
    #[arg(long = "absent", value_name = "ID")]
    absent: Vec<u8>,
    /// Put another servo on the bus: ID=MODEL (MX-28 or MX-64); repeatable.
    #[arg(long = "extra", value_name = "ID=MODEL")]
    extra: Vec<String>,
    /// Make a configured servo another model: ID=MODEL; repeatable.
    #[arg(long = "model", value_name = "ID=MODEL")]
    models: Vec<String>,
    /// Make a servo listen at another baud rate: ID=BAUD; repeatable.
    #[arg(long = "servo-baud", value_name = "ID=BAUD")]
    servo_bauds: Vec<String>,
    /// Power a servo up at another position: ID=TICKS; repeatable [default: its joint's neutral].
    #[arg(long = "start", value_name = "ID=TICKS")]
    starts: Vec<String>,
    /// A hand that moves a limp servo: ID=TICKS[,TICKS...]: each read of its position while its
    /// torque is off finds it at the next of these (as a person moving the arm between two
    /// looks); repeatable.
    #[arg(long = "hand", value_name = "ID=TICKS,...")]
    hands: Vec<String>,
}

fn pair<'a>(flag: &str, spec: &'a str) -> anyhow::Result<(u8, &'a str)> {
    let (id, value) = spec.split_once('=').with_context(|| format!("--{flag} {spec}: expected ID=VALUE"))?;
    let id = id.trim().parse().with_context(|| format!("--{flag} {spec}: `{id}` is not a servo id"))?;
    Ok((id, value.trim()))
}

fn model(flag: &str, spec: &str, name: &str) -> anyhow::Result<ServoModel> {
    match name {
        "MX-28" => Ok(ServoModel::Mx28),
        "MX-64" => Ok(ServoModel::Mx64),
        _ => anyhow::bail!("--{flag} {spec}: `{name}` is not MX-28 or MX-64"),
    }
}

/// The servos of `nico` as the flags change them.
fn servos(args: &Args, nico: &NicoConfig) -> anyhow::Result<EmulatorConfig> {
    let mut cfg = EmulatorConfig::from_nico(nico);
    if let Some(p) = args.protocol.as_deref() {
        cfg.protocol = if p == "1.0" { Protocol::V1 } else { Protocol::V2 };
    }
    if let Some(b) = args.baud {
        cfg.baud = b;
    }
    cfg.model_wire_time = args.wire_time;
    for id in &args.absent {
        anyhow::ensure!(cfg.servos.iter().any(|s| s.id == *id), "--absent {id}: no such servo in the config");
        cfg.servos.retain(|s| s.id != *id);
    }
    for spec in &args.extra {
        let (id, name) = pair("extra", spec)?;
        anyhow::ensure!(!cfg.servos.iter().any(|s| s.id == id), "--extra {spec}: id {id} is on the bus already");
        cfg.servos.push(ServoSpec::new(id, model("extra", spec, name)?, 2048));
    }
    let find = |cfg: &mut EmulatorConfig, flag: &str, spec: &str, id: u8| -> anyhow::Result<usize> {
        cfg.servos.iter().position(|s| s.id == id).with_context(|| format!("--{flag} {spec}: no servo {id} on the bus"))
    };
    for spec in &args.models {
        let (id, name) = pair("model", spec)?;
        let k = find(&mut cfg, "model", spec, id)?;
        cfg.servos[k].model = model("model", spec, name)?;
    }
    for spec in &args.servo_bauds {
        let (id, baud) = pair("servo-baud", spec)?;
        let k = find(&mut cfg, "servo-baud", spec, id)?;
        cfg.servos[k].baud =
            Some(baud.parse().with_context(|| format!("--servo-baud {spec}: `{baud}` is not a rate"))?);
    }
    for spec in &args.starts {
        let (id, ticks) = pair("start", spec)?;
        let k = find(&mut cfg, "start", spec, id)?;
        let ticks: u32 = ticks.parse().with_context(|| format!("--start {spec}: `{ticks}` is not a tick count"))?;
        anyhow::ensure!(ticks <= 4095, "--start {spec}: ticks run 0..=4095");
        cfg.servos[k].start_ticks = ticks;
    }
    Ok(cfg)
}

/// The ticks of a `--hand` or `move` spec.
fn ticks_list(flag: &str, spec: &str, list: &str) -> anyhow::Result<Vec<u32>> {
    list.split(',')
        .map(|t| {
            let t = t.trim();
            let v: u32 = t.parse().with_context(|| format!("{flag} {spec}: `{t}` is not a tick count"))?;
            anyhow::ensure!(v <= 4095, "{flag} {spec}: ticks run 0..=4095");
            Ok(v)
        })
        .collect()
}

/// One control line from standard input; the answer is printed on standard output.
fn control(emulator: &Emulator, line: &str) -> anyhow::Result<String> {
    let (command, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
    let rest = rest.trim();
    match command {
        "fault" => {
            let (id, fault) = Fault::parse_spec(rest).map_err(anyhow::Error::msg)?;
            anyhow::ensure!(emulator.set_fault(id, fault), "fault: no servo {id}");
            Ok(format!("ok fault {id} {fault:?}"))
        }
        "clear" => {
            let id: u8 = rest.parse().with_context(|| format!("clear: `{rest}` is not a servo id"))?;
            anyhow::ensure!(emulator.set_fault(id, Fault::default()), "clear: no servo {id}");
            Ok(format!("ok clear {id}"))
        }
        "move" => {
            let (id, ticks) = pair("move", rest)?;
            let ticks = ticks_list("move", rest, ticks)?;
            anyhow::ensure!(ticks.len() == 1, "move {rest}: one position");
            anyhow::ensure!(emulator.set_position(id, ticks[0]), "move: no servo {id}");
            Ok(format!("ok move {id} {}", ticks[0]))
        }
        "state" => {
            let mut out = String::new();
            for id in emulator.ids() {
                if let Some(s) = emulator.snapshot(id) {
                    out.push_str(&format!(
                        "servo {id}: position {:.0} ticks, goal {} ticks, {} writes, torque {}\n",
                        s.position_ticks,
                        s.goal_ticks,
                        s.writes_received,
                        if s.torque_enabled { "on" } else { "off" }
                    ));
                }
            }
            Ok(format!("{out}ok state"))
        }
        _ => anyhow::bail!("unknown command `{command}` (fault ID=KIND, clear ID, move ID=TICKS, state)"),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let path = args.nico_config.clone().unwrap_or_else(mimic_nico::NicoConfig::in_effect_path);
    let nico = NicoConfig::load(&path)?;
    let link = args.link.clone().unwrap_or_else(|| PathBuf::from(&nico.bus.port));
    let cfg = servos(&args, &nico)?;
    let faults = args
        .faults
        .iter()
        .map(|f| Fault::parse_spec(f).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut hands = Vec::new();
    for spec in &args.hands {
        let (id, list) = pair("hand", spec)?;
        hands.push((id, ticks_list("--hand", spec, list)?));
    }
    let (tx, rx) = std::sync::mpsc::channel();
    let signal_tx = tx.clone();
    ctrlc::set_handler(move || {
        let _ = signal_tx.send(());
    })
    .context("installing the SIGINT/SIGTERM handler")?;
    let (protocol, baud, count) = (cfg.protocol, cfg.baud, cfg.servos.len());
    let emulator = Arc::new(Emulator::start_with_link(cfg, &link)?);
    for (id, fault) in faults {
        anyhow::ensure!(emulator.set_fault(id, fault), "--fault: no servo with id {id} on the bus");
        tracing::warn!(id, ?fault, "servo-sim: fault injected");
    }
    for (id, ticks) in hands {
        anyhow::ensure!(emulator.queue_hand_positions(id, &ticks), "--hand: no servo with id {id} on the bus");
    }
    tracing::info!(
        servos = count,
        protocol = mimic_motors::controller::protocol_name(protocol),
        baud,
        pty = %emulator.slave_path().display(),
        link = %link.display(),
        "servo-sim: serving until SIGINT/SIGTERM"
    );
    {
        // Control lines; the end of standard input (e.g. /dev/null) just ends this thread.
        let emulator = emulator.clone();
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                let line = line.trim();
                if line.is_empty() {
                    continue;
                }
                match control(&emulator, line) {
                    Ok(answer) => println!("{answer}"),
                    Err(e) => println!("error {e:#}"),
                }
            }
        });
    }
    // Wait for the signal; a closed channel (handler gone) also ends the run.
    let _ = rx.recv();
    drop(tx);
    let stats = emulator.stats();
    for id in emulator.ids() {
        if let Some(s) = emulator.snapshot(id) {
            tracing::info!(
                id,
                position_ticks = s.position_ticks.round(),
                torque = s.torque_enabled,
                "servo-sim: final state"
            );
        }
    }
    // The control thread may still hold a reference: stop the emulator through it either way.
    match Arc::try_unwrap(emulator) {
        Ok(emulator) => emulator.stop(),
        Err(shared) => shared.stop_serving(),
    }
    tracing::info!(
        packets = stats.packets,
        rejected = stats.rejected,
        replies = stats.replies,
        "servo-sim: stopped, link removed"
    );
    Ok(())
}
