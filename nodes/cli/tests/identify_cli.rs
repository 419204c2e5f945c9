//! `pendulum identify` and `pendulum validate` end to end on recordings written in-process: the
//! simulator library plays the double pendulum (quantised, noisy encoders), the recorder's
//! writer makes the MCAP files, the binary fits from a start rig 20 % off.

use std::path::{Path, PathBuf};
use std::process::Command;

use pendulum_identify::{Multisine, MultisineSpec};
use pendulum_model::{rig::builtin, CartPendulum, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, RcpSample, Time};
use pendulum_recorder::BagWriter;
use pendulum_sim::{initial_state, SimConfig, Simulator};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Records a run of `rig` from `theta0` for `secs` s with cart acceleration u(t) to `path`
/// (`with_commands = false` leaves out rcp/command).
fn record(
    path: &Path,
    rig: &Rig,
    theta0: &[f64],
    secs: f64,
    u: &dyn Fn(f64) -> f64,
    with_commands: bool,
) {
    let n = rig.links.len();
    let map = ChannelMap::for_links(n);
    let cfg = SimConfig {
        encoder_noise_counts: 0.5,
        channels: map.clone(),
        ..SimConfig::default()
    };
    let x0 = initial_state(&CartPendulum::new(rig).unwrap(), theta0, 0.0).unwrap();
    let mut sim = Simulator::new(rig, cfg, &x0).unwrap();
    let _ = std::fs::remove_file(path);
    let mut w = BagWriter::create(path).unwrap();
    let cs = w
        .add_topic::<RcpSample>("/cart_pendulum/rcp/sample", "")
        .unwrap();
    let cc = with_commands.then(|| {
        w.add_topic::<RcpCommand>("/cart_pendulum/rcp/command", "")
            .unwrap()
    });
    let dt = sim.period();
    let mut pending = vec![];
    for k in 0..(secs / dt).round() as usize {
        let out = sim.tick(&pending, Time::default());
        let t = 1_000_000 * k as u64 + 1;
        w.write_message(cs, out.sample.sequence, t, t, &out.sample)
            .unwrap();
        let mut c = RcpCommand {
            sequence: k as u32 + 1,
            answers_sample: out.sample.sequence,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        c.dac[map.accel_dac] = map.accel_to_volts(u((k as f64 + 1.5) * dt));
        if let Some(cc) = cc {
            w.write_message(cc, c.sequence, t + 500, t + 500, &c)
                .unwrap();
        }
        pending = vec![c];
    }
    w.finish().unwrap();
}

fn pendulum(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn identify_and_validate_from_bags() {
    let dir = std::env::temp_dir().join(format!("pendulum-identify-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| dir.join(n).display().to_string();
    let truth = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let ms = Multisine::new(MultisineSpec {
        duration_s: 6.0,
        f_min_hz: 0.3,
        f_max_hz: 4.0,
        components: 10,
        ramp_s: 0.8,
        max_position_m: 0.3,
        max_velocity_m_s: 1.5,
        max_accel_m_s2: 8.0,
    })
    .unwrap();
    record(
        Path::new(&p("swing1.mcap")),
        &truth,
        &[-140.0 * DEG, 0.0],
        3.0,
        &|_| 0.0,
        true,
    );
    record(
        Path::new(&p("swing2.mcap")),
        &truth,
        &[-180.0 * DEG, 80.0 * DEG],
        3.0,
        &|_| 0.0,
        true,
    );
    record(
        Path::new(&p("ms.mcap")),
        &truth,
        &[-180.0 * DEG, 0.0],
        6.0,
        &|t| ms.acceleration(t),
        true,
    );
    record(
        Path::new(&p("held.mcap")),
        &truth,
        &[-160.0 * DEG, 30.0 * DEG],
        4.0,
        &|t| 0.5 * ms.acceleration(t + 1.0),
        true,
    );
    let start = "nodes/identify/rigs/double-off20.yaml";
    let out = p("identified.yaml");
    let (code, stdout, stderr) = pendulum(&[
        "identify",
        &p("swing1.mcap"),
        &p("swing2.mcap"),
        &p("ms.mcap"),
        "--rig",
        start,
        "--out",
        &out,
        "--noise",
        "0.5",
        "--truth",
        "nodes/model/rigs/double.yaml",
    ]);
    eprintln!("{stdout}\n{}", stderr.lines().last().unwrap_or(""));
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("iteration"), "no progress on stderr");
    assert!(
        stdout.contains("c2") && stdout.contains("NOT IDENTIFIED"),
        "{stdout}"
    );
    // The written rig is what the planner and controllers load, and carries the fit.
    let rig = Rig::load(&out).unwrap();
    let got = pendulum_identify::Combos::from_rig(&rig)
        .unwrap()
        .scale_free();
    let want = pendulum_identify::Combos::from_rig(&truth)
        .unwrap()
        .scale_free();
    for ((n, g, _), (_, w, _)) in got.iter().zip(&want) {
        if !n.starts_with("c2") {
            assert!((g / w - 1.0).abs() < 0.02, "{n}: {g} vs {w}");
        }
    }
    let png = p("validate.png");
    let (code, stdout, stderr) = pendulum(&[
        "validate",
        &p("held.mcap"),
        "--rig",
        &out,
        "--baseline",
        start,
        "--plot",
        &png,
    ]);
    eprintln!("{stdout}");
    assert_eq!(code, 0, "{stderr}");
    let first = stdout.lines().next().unwrap();
    assert!(first.contains("stay within 5 deg throughout"), "{stdout}");
    assert!(
        stdout.lines().nth(1).unwrap().contains("part by 5 deg"),
        "{stdout}"
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");

    // A swing-up planned on the identified rig, run in lockstep on the true plant (the
    // simulator with the shipped rig): the 2-DOF controller must balance it.
    let plan = p("plan.json");
    let o = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args([
            "plan",
            "--rig",
            &out,
            "--from",
            "down-down",
            "--to",
            "up-up",
            "--R",
            "0.1",
            // The coarse grid the swing-up system test uses for the double (converges fast).
            "--intervals",
            "30",
            "--out",
            &plan,
        ])
        .env("PENDULUM_PLAN_CACHE", p("plan-cache"))
        .current_dir(root())
        .output()
        .unwrap();
    let plan_out = String::from_utf8_lossy(&o.stdout);
    eprintln!("{}", plan_out.lines().next().unwrap_or(""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (code, stdout, stderr) = pendulum(&[
        "validate",
        "--rig",
        &out,
        "--plan",
        &plan,
        "--plant",
        "nodes/model/rigs/double.yaml",
    ]);
    eprintln!("{stdout}");
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.lines().next().unwrap().starts_with("2-DOF")
            && stdout.lines().next().unwrap().contains("SUCCESS"),
        "{stdout}"
    );

    // Bad input: no commands recorded; and a run at rest.
    record(
        Path::new(&p("nocmd.mcap")),
        &truth,
        &[-140.0 * DEG, 0.0],
        0.5,
        &|_| 0.0,
        false,
    );
    let (code, _, stderr) = pendulum(&[
        "identify",
        &p("nocmd.mcap"),
        "--rig",
        start,
        "--out",
        &p("x.yaml"),
    ]);
    assert_eq!(code, 1);
    assert!(
        stderr.contains("/cart_pendulum/rcp/command") && stderr.contains("cart acceleration"),
        "{stderr}"
    );
    record(
        Path::new(&p("rest.mcap")),
        &truth,
        &[-180.0 * DEG, 0.0],
        1.0,
        &|_| 0.0,
        true,
    );
    let (code, _, stderr) = pendulum(&[
        "identify",
        &p("rest.mcap"),
        "--rig",
        start,
        "--out",
        &p("x.yaml"),
    ]);
    assert_eq!(code, 1);
    assert!(
        stderr.contains("too little excitation") && stderr.contains("rest"),
        "{stderr}"
    );
    assert!(
        !Path::new(&p("x.yaml")).exists(),
        "a rig was written from bad input"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
