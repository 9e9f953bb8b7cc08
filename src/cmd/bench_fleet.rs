//! `rotorwatch bench fleet --rigs 2,4,8`: N daemons on this host, one `rotorwatch fleet`.
//!
//! Real processes over Zenoh on loopback: the fleet is a Zenoh router listening on 127.0.0.1;
//! each rig is a daemon on a cracked twin scenario at real-time pace (a light analysis, I = 8,
//! one worker, 1 s hops, so CPU is not what is measured) in peer mode connecting to it. For
//! each N it reports what arrived against what each rig's results.mcap holds, the latency
//! from an alert's decision (its `decision_time_ns`) to the fleet's receipt and from any
//! message's hand-over to Zenoh (`sent_ns`) to receipt (p50, p95, one host clock), the messages
//! per second the fleet took in, and the fleet process's peak and final RSS.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use super::bench_pipeline::status_mb;
use clap::Args;

#[derive(Args, Debug)]
pub struct FleetBench {
    /// Rig counts to run, one after the other (each 1..=64).
    #[arg(value_parser = super::InRange(1usize, 64), long, value_delimiter = ',', default_value = "2,4,8")]
    pub rigs: Vec<usize>,
    /// Seconds of twin data per rig (real time; the crack starts halfway).
    #[arg(value_parser = super::InRange(20.0, 3600.0), long, default_value_t = 60.0)]
    pub duration_s: f64,
}

/// CPU seconds (user + system) a process has used.
fn cpu_s(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let f: Vec<&str> = s.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    Some(ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64)
}

fn wait_for(path: &Path, needle: &str, secs: f64) -> Result<()> {
    let t0 = Instant::now();
    while !std::fs::read_to_string(path)
        .unwrap_or_default()
        .contains(needle)
    {
        anyhow::ensure!(
            t0.elapsed().as_secs_f64() < secs,
            "no {needle:?} in {} within {secs} s",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

fn count_records(run: &Path, pred: impl Fn(&str) -> bool) -> Result<usize> {
    let mut n = 0;
    for f in rotorwatch::recording::index::files_of(
        run,
        rotorwatch::recording::index::FileKind::Results,
    )? {
        let data = std::fs::read(&f).with_context(|| f.display().to_string())?;
        n += mcap::MessageStream::new(&data)?
            .filter_map(|m| m.ok())
            .filter(|m| pred(&m.channel.topic))
            .count();
    }
    Ok(n)
}

struct Figures {
    rigs: usize,
    alerts: (usize, usize),
    orders: (usize, usize),
    alert_ms: (f64, f64),
    msg_ms: (f64, f64),
    msgs_per_s: f64,
    rss_mb: (f64, f64),
    /// Historian MCAP bytes per message received, and the envelopes' mean JSON bytes.
    hist_bytes: f64,
    json_bytes: f64,
    /// The fleet's CPU time per message received, us.
    cpu_us: f64,
}

fn one(exe: &Path, dir: &Path, n: usize, secs: f64) -> Result<Figures> {
    let d = dir.join(format!("rigs{n}"));
    std::fs::create_dir_all(&d)?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let (out, err) = (d.join("fleet.jsonl"), d.join("fleet.log"));
    let mut fleet = Command::new(exe)
        .args([
            "fleet",
            "--mode",
            "router",
            "--listen",
            &port.to_string(),
            "--json",
            "--orders",
            "--table-s",
            "5",
            "--record",
            d.join("historian.mcap").to_str().unwrap(),
        ])
        .env("ROTORWATCH_LOG", "warn")
        .stdout(std::fs::File::create(&out)?)
        .stderr(std::fs::File::create(&err)?)
        .spawn()?;
    wait_for(&err, "fleet: following", 30.0)?;
    let cfg = d.join("rig.toml");
    std::fs::write(&cfg, format!("[recording]\nraw = \"off\"\n[window]\nhop_s = 1.0\n[analysis]\nensemble = 8\nscalograms = false\n[workers]\ncount = 1\nthreads_per_worker = 1\n[fleet]\nsite = \"bench\"\nzenoh = {{ connect = [\"tcp/127.0.0.1:{port}\"] }}\n"))?;
    let tag = std::process::id() % 10000;
    let mut rigs: Vec<(String, Child)> = Vec::new();
    for k in 0..n {
        let sc = d.join(format!("sc{k}.toml"));
        let crack_s = secs / 2.0;
        std::fs::write(&sc, format!("name = \"bench\"\nseed = {}\nduration_s = {secs}\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[{crack_s}, 0.0], [{}, 0.4]]\n", 100 + k, crack_s + 0.01))?;
        let rig = format!("b{tag}r{k}");
        let child = Command::new(exe)
            .args([
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--scenario",
                sc.to_str().unwrap(),
                "--pace",
                "realtime",
                "--rig",
                &rig,
                "--out",
                d.join(&rig).to_str().unwrap(),
                "--baseline",
                d.join(format!("{rig}.json")).to_str().unwrap(),
            ])
            .env("ROTORWATCH_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(d.join(format!("{rig}.log")))?)
            .spawn()?;
        rigs.push((rig, child));
    }
    let mut peak = 0.0f64;
    let t0 = Instant::now();
    for (rig, c) in rigs.iter_mut() {
        loop {
            if let Some(st) = c.try_wait()? {
                anyhow::ensure!(
                    st.success(),
                    "rig {rig} failed: see {}",
                    d.join(format!("{rig}.log")).display()
                );
                break;
            }
            peak = peak.max(status_mb(fleet.id(), "VmHWM:").unwrap_or(0.0));
            anyhow::ensure!(
                t0.elapsed().as_secs_f64() < secs + 120.0,
                "rig {rig} did not finish"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    std::thread::sleep(Duration::from_secs(1));
    peak = peak.max(status_mb(fleet.id(), "VmHWM:").unwrap_or(0.0));
    let rss = status_mb(fleet.id(), "VmRSS:").unwrap_or(0.0);
    let cpu = cpu_s(fleet.id()).unwrap_or(f64::NAN);
    let _ = Command::new("kill")
        .args(["-TERM", &fleet.id().to_string()])
        .status();
    fleet.wait()?;
    let (mut want_alerts, mut want_orders) = (0, 0);
    for (rig, _) in &rigs {
        want_alerts += count_records(&d.join(rig), |t| t == "/alerts")?;
        want_orders += count_records(&d.join(rig), |t| t.starts_with("/orders/"))?;
    }
    let (mut alerts, mut orders, mut alert_ms, mut msg_ms) = (0, 0, vec![], vec![]);
    let (mut first, mut last, mut json_bytes) = (u64::MAX, 0u64, 0usize);
    for line in std::fs::read_to_string(&out)?.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let (Some(recv), Some(sent)) =
            (v["received_ns"].as_u64(), v["envelope"]["sent_ns"].as_u64())
        else {
            continue;
        };
        json_bytes += v["envelope"].to_string().len();
        first = first.min(recv);
        last = last.max(recv);
        msg_ms.push(recv.saturating_sub(sent) as f64 * 1e-6);
        if v["event"] == "alert" {
            alerts += 1;
            alert_ms.push(
                recv.saturating_sub(
                    v["envelope"]["record"]["decision_time_ns"]
                        .as_u64()
                        .unwrap_or(recv),
                ) as f64
                    * 1e-6,
            );
        } else {
            orders += 1;
        }
    }
    let pct = rotorwatch::dsp::stats::percentile;
    let span_s = (last.saturating_sub(first) as f64 * 1e-9).max(1e-9);
    Ok(Figures {
        rigs: n,
        alerts: (alerts, want_alerts),
        orders: (orders, want_orders),
        alert_ms: (pct(&alert_ms, 0.5), pct(&alert_ms, 0.95)),
        msg_ms: (pct(&msg_ms, 0.5), pct(&msg_ms, 0.95)),
        msgs_per_s: (alerts + orders) as f64 / span_s,
        rss_mb: (peak, rss),
        hist_bytes: std::fs::metadata(d.join("historian.mcap"))?.len() as f64
            / (alerts + orders).max(1) as f64,
        json_bytes: json_bytes as f64 / (alerts + orders).max(1) as f64,
        cpu_us: cpu * 1e6 / (alerts + orders).max(1) as f64,
    })
}

pub fn run(b: FleetBench) -> Result<()> {
    anyhow::ensure!(
        !b.rigs.is_empty() && b.rigs.iter().all(|&n| (1..=64).contains(&n)),
        "--rigs: counts of 1..=64, e.g. 2,4,8"
    );
    let exe = std::env::current_exe()?;
    let dir = std::env::temp_dir().join(format!("rw_bench_fleet_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("bench fleet: N daemons (twin, cracked at {:.0} s, real time, {:.0} s, 2 channels, 1 s hops, I = 8) -> Zenoh tcp loopback -> one `rotorwatch fleet` (router); {cores} core(s)", b.duration_s / 2.0, b.duration_s);
    println!(
        "{:>4} {:>15} {:>15} {:>20} {:>20} {:>8} {:>18} {:>16} {:>13}",
        "rigs",
        "alerts got/sent",
        "orders got/sent",
        "alert decision->rx",
        "message sent->rx",
        "msgs/s",
        "fleet RSS peak/end",
        "bytes/msg",
        "fleet CPU/msg"
    );
    println!(
        "{:>4} {:>15} {:>15} {:>20} {:>20} {:>8} {:>18} {:>16} {:>13}",
        "", "", "", "p50 / p95 ms", "p50 / p95 ms", "", "MB", "JSON / historian", "us"
    );
    for &n in &b.rigs {
        let f = one(&exe, &dir, n, b.duration_s)?;
        println!(
            "{:>4} {:>15} {:>15} {:>20} {:>20} {:>8.1} {:>18} {:>16} {:>13.0}",
            f.rigs,
            format!("{}/{}", f.alerts.0, f.alerts.1),
            format!("{}/{}", f.orders.0, f.orders.1),
            format!("{:.2} / {:.2}", f.alert_ms.0, f.alert_ms.1),
            format!("{:.2} / {:.2}", f.msg_ms.0, f.msg_ms.1),
            f.msgs_per_s,
            format!("{:.1} / {:.1}", f.rss_mb.0, f.rss_mb.1),
            format!("{:.0} / {:.0}", f.json_bytes, f.hist_bytes),
            f.cpu_us
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
