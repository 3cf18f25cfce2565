//! `mimic servo`: NICO's servos by hand, outside the pipeline: find them on the bus (`scan`),
//! calibrate the angle -> motor map (`calibrate`), check it by eye (`move`, `neutral`) and put
//! the arms down (`park`). Logic: `mimic_motors::{scan, manual}` (the bus) and
//! `mimic_nico::calibration` (the file and the reference poses).

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mimic_common::{ArmJoint, NicoJoint};
use mimic_motors::manual::{JointBus, MoveOutcome};
use mimic_motors::scan::{self, ScanOptions};
use mimic_nico::calibration::{self, Endpoints};
use mimic_nico::{NicoConfig, Protocol};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Cmd,
}

/// Which bus and which NICO config.
#[derive(clap::Args, Clone)]
struct Bus {
    /// Serial port of the servo bus (e.g. /dev/ttyUSB0, or the link of a `mimic servo-sim`).
    #[arg(long)]
    port: PathBuf,
    /// Dynamixel protocol of the servos [default: bus.protocol of the NICO config].
    #[arg(long, value_parser = ["1.0", "2.0"])]
    protocol: Option<String>,
    /// Baud rate [default: bus.baud of the NICO config].
    #[arg(long)]
    baud: Option<u32>,
    /// NICO config: servo ids, models, limits, the map [default: the user's calibrated nico.toml,
    /// $XDG_CONFIG_HOME/nico-mimic/nico.toml, if it exists, else config/nico.toml].
    #[arg(long)]
    nico_config: Option<PathBuf>,
    /// How long to wait for each servo's reply, ms.
    #[arg(long, default_value_t = 100)]
    reply_timeout_ms: u64,
}

impl Bus {
    fn nico_path(&self) -> PathBuf {
        self.nico_config.clone().unwrap_or_else(NicoConfig::in_effect_path)
    }

    /// The NICO config with the bus overrides applied.
    fn nico(&self) -> Result<NicoConfig> {
        let mut nico = NicoConfig::load(&self.nico_path())?;
        if let Some(p) = self.protocol.as_deref() {
            nico.bus.protocol = parse_protocol(p);
        }
        if let Some(b) = self.baud {
            nico.bus.baud = b;
        }
        nico.bus.port = self.port.display().to_string();
        Ok(nico)
    }

    fn open(&self, nico: &NicoConfig, joints: &[NicoJoint]) -> Result<JointBus> {
        Ok(JointBus::open(nico, &self.port, Duration::from_millis(self.reply_timeout_ms), joints)?)
    }
}

fn parse_protocol(p: &str) -> Protocol {
    if p == "1.0" {
        Protocol::V1
    } else {
        Protocol::V2
    }
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Ping every id at each baud rate and protocol (as Dynamixel Wizard does) and compare what
    /// answers with the NICO config: missing, unexpected, wrong model, wrong baud rate.
    Scan {
        /// Serial port of the servo bus.
        #[arg(long)]
        port: PathBuf,
        /// Protocols to try.
        #[arg(long, default_value = "both", value_parser = ["1.0", "2.0", "both"])]
        protocol: String,
        /// Baud rates to try, comma-separated [default: the config's, then every standard rate].
        #[arg(long, value_delimiter = ',')]
        baud: Vec<u32>,
        /// Ping only these ids, comma-separated [default: every id 0..=252].
        #[arg(long, value_delimiter = ',')]
        ids: Vec<u8>,
        /// How long to wait for each ping's reply, ms (USB adapters add up to 16 ms).
        #[arg(long, default_value_t = 34)]
        timeout_ms: u64,
        /// NICO config to compare with [default: the user's calibrated nico.toml if it exists, else
        /// config/nico.toml].
        #[arg(long)]
        nico_config: Option<PathBuf>,
    },
    /// Guided calibration of the angle -> motor map: for each joint, its torque goes off, you
    /// move NICO's arm to the joint's two reference poses and press Enter at each; the positions
    /// read become the joint's `motor_deg` in your nico.toml (comments kept, a backup beside it).
    Calibrate {
        /// Joints to calibrate [default: the ten the reconstruction drives; shoulder yaw is held
        /// neutral and left out].
        joints: Vec<String>,
        #[command(flatten)]
        bus: Bus,
        /// Write the result here [default: the file of --nico-config when given, else your
        /// nico.toml in $XDG_CONFIG_HOME/nico-mimic/, created from the one in effect].
        #[arg(long, short, alias = "out")]
        output: Option<PathBuf>,
        /// Answer the prompts from this file, one line per prompt (Enter = an empty line, the
        /// final question `y`); lines starting with # are skipped. For tests and repeat runs.
        #[arg(long)]
        script: Option<PathBuf>,
        /// Accept endpoints that run the other way than the config's (a servo mounted the other
        /// way round); without it such a result is refused.
        #[arg(long)]
        allow_reverse: bool,
        /// Where to write the pictures of the reference poses [default: a temporary folder].
        #[arg(long)]
        pictures: Option<PathBuf>,
    },
    /// Move one joint slowly to an angle (NICO degrees, within its limits) and hold it there.
    Move {
        /// NICO joint name, e.g. l_elbow_y.
        joint: String,
        /// Goal in NICO degrees.
        #[arg(allow_hyphen_values = true)]
        deg: f64,
        #[command(flatten)]
        bus: Bus,
        /// Speed, degrees per second.
        #[arg(long, default_value_t = 20.0)]
        velocity_dps: f64,
    },
    /// Move every arm joint slowly to its neutral pose (neutral_deg) and hold it there.
    Neutral {
        #[command(flatten)]
        bus: Bus,
        /// Speed, degrees per second.
        #[arg(long, default_value_t = 20.0)]
        velocity_dps: f64,
    },
    /// Move every arm joint slowly to its rest pose (rest_deg), then switch the torque off.
    Park {
        #[command(flatten)]
        bus: Bus,
        /// Speed, degrees per second.
        #[arg(long, default_value_t = 15.0)]
        velocity_dps: f64,
    },
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        Cmd::Scan { port, protocol, baud, ids, timeout_ms, nico_config } => {
            scan_bus(&port, &protocol, baud, ids, timeout_ms, nico_config)
        }
        Cmd::Calibrate { joints, bus, output, script, allow_reverse, pictures } => {
            let answers = match &script {
                Some(path) => Answers::script(path)?,
                None => Answers::Terminal,
            };
            calibrate(&joints, &bus, output, answers, allow_reverse, pictures)
        }
        Cmd::Move { joint, deg, bus, velocity_dps } => {
            let j = parse_joint(&joint)?;
            let nico = bus.nico()?;
            let mut b = bus.open(&nico, &[j])?;
            report_moves(&b.move_slowly(&[(j, deg)], velocity_dps, TOLERANCE_DEG, move_timeout(velocity_dps))?);
            println!("torque stays on; `mimic servo park --port {}` puts the arms down", bus.port.display());
            Ok(())
        }
        Cmd::Neutral { bus, velocity_dps } => {
            pose_all(&bus, velocity_dps, |j| j.neutral_deg)?;
            println!("torque stays on; `mimic servo park --port {}` puts the arms down", bus.port.display());
            Ok(())
        }
        Cmd::Park { bus, velocity_dps } => {
            let mut b = pose_all(&bus, velocity_dps, |j| j.rest_deg())?;
            for j in NicoJoint::all() {
                b.set_torque(j, false)?;
            }
            println!("torque off");
            Ok(())
        }
    }
}

/// Moves every arm joint slowly to the pose `deg_of` gives it; the bus, torque on.
fn pose_all(bus: &Bus, velocity_dps: f64, deg_of: impl Fn(&mimic_nico::JointConfig) -> f64) -> Result<JointBus> {
    let nico = bus.nico()?;
    let all: Vec<NicoJoint> = NicoJoint::all().collect();
    let mut b = bus.open(&nico, &all)?;
    let targets: Vec<(NicoJoint, f64)> = nico.by_index().into_iter().zip(&all).map(|(c, &j)| (j, deg_of(c))).collect();
    report_moves(&b.move_slowly(&targets, velocity_dps, TOLERANCE_DEG, move_timeout(velocity_dps))?);
    Ok(b)
}

/// A joint has arrived within this of its goal.
const TOLERANCE_DEG: f64 = 2.0;

/// Long enough for the longest move a joint has (360 degrees) at `velocity_dps`, plus settling.
fn move_timeout(velocity_dps: f64) -> Duration {
    Duration::from_secs_f64(360.0 / velocity_dps.max(1.0) + 3.0)
}

fn report_moves(outcomes: &[MoveOutcome]) {
    for o in outcomes {
        println!(
            "{:<13} goal {:>7.1}  now {:>7.1}  {}",
            o.joint.name(),
            o.target_deg,
            o.present_deg,
            if o.settled { "ok" } else { "NOT SETTLED (blocked, or too slow for the timeout)" }
        );
    }
}

fn parse_joint(name: &str) -> Result<NicoJoint> {
    NicoJoint::from_name(name).with_context(|| {
        format!(
            "`{name}` is not one of NICO's arm joints ({})",
            NicoJoint::all().map(|j| j.name()).collect::<Vec<_>>().join(", ")
        )
    })
}

fn scan_bus(
    port: &Path,
    protocol: &str,
    bauds: Vec<u32>,
    ids: Vec<u8>,
    timeout_ms: u64,
    nico_config: Option<PathBuf>,
) -> Result<()> {
    let nico_path = nico_config.unwrap_or_else(NicoConfig::in_effect_path);
    let mut nico = NicoConfig::load(&nico_path)?;
    nico.bus.port = port.display().to_string();
    let bauds = if bauds.is_empty() {
        let mut b = vec![nico.bus.baud];
        b.extend(scan::SCAN_BAUDS.iter().filter(|r| **r != nico.bus.baud));
        b
    } else {
        bauds
    };
    let protocols = match protocol {
        "both" => vec![Protocol::V2, Protocol::V1],
        p => vec![parse_protocol(p)],
    };
    let opts = ScanOptions {
        protocols,
        bauds,
        ids: (!ids.is_empty()).then_some(ids),
        reply_timeout: Duration::from_millis(timeout_ms),
    };
    eprintln!("scanning {} (compared with {})", port.display(), nico_path.display());
    let found = scan::scan(port, &opts, |p, baud, here| {
        eprintln!(
            "  Protocol {} at {baud} baud: {} servo{}",
            mimic_motors::controller::protocol_name(p),
            here.len(),
            if here.len() == 1 { "" } else { "s" }
        );
    })?;
    let cmp = scan::compare(&found, &nico);
    print!("{}", scan::report(&found, &cmp));
    if !opts.protocols.contains(&nico.bus.protocol) || !opts.bauds.contains(&nico.bus.baud) {
        println!(
            "note: the scan did not try the configured Protocol {} at {} baud, so every configured servo counts as missing there",
            mimic_motors::controller::protocol_name(nico.bus.protocol),
            nico.bus.baud
        );
    }
    for j in cmp.with_hardware_error() {
        let bits = j.servo.as_ref().and_then(|s| s.hardware_error).unwrap_or(0);
        println!("  {} (id {}): {}", j.joint, j.id, mimic_motors::servo_info::hardware_error_advice(bits));
    }
    if !cmp.all_as_configured() {
        bail!("the bus does not match {} (see above)", nico_path.display());
    }
    Ok(())
}

/// Where the answers to the prompts come from.
enum Answers {
    Terminal,
    /// The lines of a script, in order.
    Script {
        path: PathBuf,
        lines: std::vec::IntoIter<String>,
    },
}

impl Answers {
    fn script(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading the script {}", path.display()))?;
        let lines: Vec<String> =
            text.lines().filter(|l| !l.trim_start().starts_with('#')).map(|l| l.trim().to_string()).collect();
        Ok(Answers::Script { path: path.to_path_buf(), lines: lines.into_iter() })
    }

    /// Shows `prompt` and returns the answer line.
    fn ask(&mut self, prompt: &str) -> Result<String> {
        print!("{prompt} ");
        std::io::stdout().flush().ok();
        match self {
            Answers::Terminal => {
                let mut line = String::new();
                if std::io::stdin().lock().read_line(&mut line)? == 0 {
                    bail!("standard input ended at the prompt: {prompt}");
                }
                Ok(line.trim().to_string())
            }
            Answers::Script { path, lines } => {
                let line = lines
                    .next()
                    .with_context(|| format!("the script {} ended at the prompt: {prompt}", path.display()))?;
                println!("{line}");
                Ok(line)
            }
        }
    }
}

/// The joints `calibrate` does by default: every one the reconstruction drives.
fn default_joints() -> Vec<NicoJoint> {
    NicoJoint::all().filter(|j| j.joint != ArmJoint::ShoulderYaw).collect()
}

/// NICO at `joint`'s reference pose `k` under the current map (the others at neutral), as
/// `mimic render` draws it.
fn picture(nico: &NicoConfig, joint: NicoJoint, k: usize, dir: &Path) -> Result<PathBuf> {
    let joints = nico.by_index();
    let mut robot_deg: [f64; 12] = std::array::from_fn(|i| joints[i].neutral_deg);
    let cfg = nico.joint(joint).context("joint missing from the config")?;
    robot_deg[joint.index()] = cfg.clamp_to_limits(cfg.motor_deg[k]);
    // NICO's two panels (front, side); the person's panel stays empty here.
    let figure = mimic_motors::render::render_figure(None, None, &robot_deg);
    let panel = mimic_motors::render::PANEL_PX;
    let img = image::imageops::crop_imm(&figure, panel, 0, 2 * panel, panel).to_image();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(format!("{}-pose{}.png", joint.name(), k + 1));
    img.save(&path).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The joint's torque goes back on when calibrating it ends, however it ends (the arm must not
/// stay limp).
struct Limp<'a> {
    bus: &'a mut JointBus,
    joint: NicoJoint,
}

impl Drop for Limp<'_> {
    fn drop(&mut self) {
        match self.bus.set_torque(self.joint, true) {
            Ok(()) => println!("  torque on: {} holds where it is", self.joint.name()),
            Err(e) => eprintln!("  could not switch {}'s torque back on: {e:#}", self.joint.name()),
        }
    }
}

fn calibrate(
    names: &[String],
    bus: &Bus,
    out: Option<PathBuf>,
    mut answers: Answers,
    allow_reverse: bool,
    pictures: Option<PathBuf>,
) -> Result<()> {
    let joints = if names.is_empty() {
        default_joints()
    } else {
        names.iter().map(|n| parse_joint(n)).collect::<Result<Vec<_>>>()?
    };
    let source = bus.nico_path();
    let target = match (out, &bus.nico_config) {
        (Some(out), _) => out,
        (None, Some(path)) => path.clone(),
        (None, None) => NicoConfig::user_path().context(
            "no user config folder (neither $XDG_CONFIG_HOME nor $HOME is set): name the file to write with --output",
        )?,
    };
    let nico = bus.nico()?;
    let text = std::fs::read_to_string(&source).with_context(|| format!("reading {}", source.display()))?;
    let pictures =
        pictures.unwrap_or_else(|| std::env::temp_dir().join(format!("nico-mimic-calibrate-{}", std::process::id())));
    println!(
        "calibrating {} joint{} on {} (Protocol {}, {} baud), starting from {}",
        joints.len(),
        if joints.len() == 1 { "" } else { "s" },
        bus.port.display(),
        mimic_motors::controller::protocol_name(nico.bus.protocol),
        nico.bus.baud,
        source.display()
    );
    let mut b = bus.open(&nico, &joints)?;
    let mut results: Vec<Endpoints> = Vec::new();
    for &joint in &joints {
        let cfg = nico.joint(joint).context("joint missing from the config")?.clone();
        println!(
            "\n== {} (servo {}, {}): {} {:?} maps onto motor_deg {:?} now",
            cfg.name,
            cfg.servo_id,
            cfg.model.name(),
            joint.joint.name(),
            cfg.analytic_deg,
            cfg.motor_deg
        );
        let hardware = b.hardware_error(joint)?;
        if hardware != 0 {
            bail!(
                "{} reports a hardware error ({}): {}",
                cfg.name,
                mimic_motors::servo_info::hardware_error_names(hardware),
                mimic_motors::servo_info::hardware_error_advice(hardware)
            );
        }
        answers.ask(&format!(
            "Hold NICO's {} arm: Enter switches {}'s torque off and the joint goes limp.",
            joint.arm.name(),
            cfg.name
        ))?;
        b.set_torque(joint, false)?;
        let limp = Limp { bus: &mut b, joint };
        let mut measured = [0.0; 2];
        for (k, (&theta, reading)) in cfg.analytic_deg.iter().zip(measured.iter_mut()).enumerate() {
            println!("  pose {}: {}", k + 1, calibration::pose_description(joint, theta));
            println!(
                "  picture (NICO at it under the present map): {}",
                picture(&nico, joint, k, &pictures)?.display()
            );
            answers.ask(&format!("  Move NICO's arm to pose {}, then press Enter.", k + 1))?;
            let (deg, ticks) = limp.bus.present(joint)?;
            println!("  read {deg:.1} degrees ({ticks} ticks)");
            *reading = deg;
        }
        drop(limp);
        let e = calibration::check_endpoints(&cfg, measured, allow_reverse)?;
        println!("  {}: motor_deg {:?} -> {:?}", e.joint, e.old_deg, e.new_deg);
        results.push(e);
    }
    let new_text = calibration::write_endpoints(&text, &target, &results)?;
    println!();
    for e in &results {
        println!("{:<13} motor_deg {:?} -> {:?}", e.joint, e.old_deg, e.new_deg);
    }
    let answer = answers.ask(&format!("Write these into {}? [y/N]", target.display()))?;
    if !answer.eq_ignore_ascii_case("y") && !answer.eq_ignore_ascii_case("yes") {
        println!("nothing written");
        return Ok(());
    }
    let backup = calibration::save_with_backup(&target, &new_text)?;
    println!("wrote {}", target.display());
    if let Some(backup) = backup {
        println!("backup of the previous file: {}", backup.display());
    }
    if Some(&target) == NicoConfig::user_path().as_ref() {
        println!("the programs use this file from now on instead of config/nico.toml");
    }
    Ok(())
}
