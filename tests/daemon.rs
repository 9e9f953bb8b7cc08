//! The daemon end to end: the real binary, real iceoryx2 services, real MCAP files read back.
//! Each test uses its own rig name (its own services) and run directory.

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rotorwatch::recording::index::{files_of, FileKind};
use rotorwatch::recording::{RawMessage, RawReader, RawWriter, SampleBlock};

fn bin() -> Command {
    common::bin()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw_daemon_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn rig(name: &str) -> String {
    format!("t{}{name}", std::process::id() % 100000)
}

/// A lighter analysis for tests that check plumbing, not detection: I = 20, one worker.
fn light_config(d: &Path, extra: &str) -> PathBuf {
    light_config_as(d, "light.toml", "", extra)
}

/// [`light_config`] in file `name`, with more `[analysis]` keys.
fn light_config_as(d: &Path, name: &str, analysis: &str, extra: &str) -> PathBuf {
    let p = d.join(name);
    std::fs::write(&p, format!("[analysis]\nensemble = 20\nscalograms = false\n{analysis}[workers]\ncount = 1\n{extra}")).unwrap();
    p
}

fn short_scenario(d: &Path, secs: f64, crack_at: f64) -> PathBuf {
    common::short_scenario(d, secs, crack_at)
}

/// [`short_scenario`] and its `rotorwatch simulate` recording (`sim.mcap` in `d`).
fn simulated(d: &Path, secs: f64, crack_at: f64) -> (PathBuf, PathBuf) {
    let sc = short_scenario(d, secs, crack_at);
    let rec = d.join("sim.mcap");
    ok(&bin()
        .args([
            "simulate",
            sc.to_str().unwrap(),
            "-o",
            rec.to_str().unwrap(),
        ])
        .output()
        .unwrap());
    (sc, rec)
}

/// A daemon on the live source of rig `r` (run directory `d/run`, log `d/daemon.log`), once it
/// waits for frames.
fn live_daemon(cfg: &Path, r: &str, d: &Path) -> (Child, PathBuf) {
    let log = d.join("daemon.log");
    let daemon = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--rig",
            r,
            "--out",
            d.join("run").to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    wait_for_text(&log, "Waiting for the first frame", 30.0);
    (daemon, log)
}

/// `rotorwatch run --config CFG --replay REC --pace max` into `out`, baseline `base`.
/// The arguments of `run` on a twin scenario at full speed.
fn scenario_run(cfg: &Path, scenario: &Path, rig: &str, out: &Path, base: &Path) -> Vec<String> {
    [
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        scenario.to_str().unwrap(),
        "--pace",
        "max",
        "--rig",
        rig,
        "--out",
        out.to_str().unwrap(),
        "--baseline",
        base.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

fn run_replay(cfg: &Path, rec: &Path, rig: &str, out: &Path, base: &Path) -> String {
    ok(&bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--replay",
            rec.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            rig,
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            base.to_str().unwrap(),
        ])
        .output()
        .unwrap())
}

/// [`ok`], returning stdout.
fn ok_stdout(o: &Output) -> String {
    ok(o);
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {err}",
        o.status,
        String::from_utf8_lossy(&o.stdout)
    );
    err.into_owned()
}

/// A run's files of `kind`, in its index's order.
fn run_files(run: &Path, kind: FileKind) -> Vec<PathBuf> {
    files_of(run, kind).unwrap_or_else(|e| panic!("{e}"))
}

/// JSON messages of `topic` across a run's results files (or in one file), each finished.
fn records(path: &Path, topic: &str) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for f in run_files(path, FileKind::Results) {
        let data = std::fs::read(&f).unwrap();
        assert!(
            mcap::Summary::read(&data).unwrap().is_some(),
            "{} has a summary (finished)",
            f.display()
        );
        out.extend(
            mcap::MessageStream::new(&data)
                .unwrap()
                .map(|m| m.unwrap())
                .filter(|m| m.channel.topic == topic)
                .map(|m| serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()),
        );
    }
    out
}

/// Bytes of every file in a directory.
fn dir_bytes(d: &Path) -> u64 {
    std::fs::read_dir(d)
        .map(|es| {
            es.filter_map(|e| e.ok())
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

fn alerts(path: &Path) -> Vec<serde_json::Value> {
    records(path, "/alerts")
}

/// Lines of a consumer's stdout, read on a thread until EOF.
fn collect_lines(child: &mut Child) -> std::thread::JoinHandle<Vec<String>> {
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || BufReader::new(out).lines().map_while(Result::ok).collect())
}

fn kill9(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-9", &child.id().to_string()])
        .status();
    let _ = child.wait();
}

#[test]
fn default_scenario_learns_alerts_and_every_consumer_gets_every_alert() {
    let d = dir("default");
    let r = rig("def");
    let mut rs = bin()
        .args(["alerts", "--rig", &r])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let rs_lines = collect_lines(&mut rs);
    // A consumer killed with -9 mid-run must not stall the daemon.
    let mut victim = bin()
        .args(["alerts", "--rig", &r])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let py = common::peer_python_or_skip("python alert consumer");
    let mut py_child = py.map(|py| {
        Command::new(py)
            .arg(common::root().join("examples/alerts_consumer.py"))
            .args(["--rig", &r])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    });
    let py_lines = py_child.as_mut().map(collect_lines);
    let daemon = bin()
        .args([
            "run",
            "--pace",
            "max",
            "--rig",
            &r,
            "--out",
            d.join("run").to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    kill9(&mut victim);
    let t0 = Instant::now();
    let out = daemon.wait_with_output().unwrap();
    ok(&out);
    eprintln!(
        "default run: {:.1} s\n{}",
        t0.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&out.stdout)
    );
    let results = d.join("run");
    let all = alerts(&results);
    let learned: Vec<_> = all.iter().filter(|a| a["kind"] == "learned").collect();
    let raised: Vec<_> = all.iter().filter(|a| a["kind"] == "raised").collect();
    assert_eq!(
        learned.len(),
        2,
        "both displacement channels learn their baseline: {all:?}"
    );
    assert!(!raised.is_empty(), "the crack raises an alert: {all:?}");
    for a in &raised {
        // The crack appears at 72 s; nothing is raised before it.
        assert!(
            a["start_s"].as_f64().unwrap() >= 68.0,
            "alert before the crack: {a}"
        );
        assert!(
            a["amp_2x"].as_f64().unwrap() > 0.0
                && a["deviation"].as_f64().unwrap() > a["radius"].as_f64().unwrap()
        );
        // The ranked cause: a crack first, with its evidence, beside the other two.
        let causes: Vec<&str> = a["cause"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["cause"].as_str().unwrap())
            .collect();
        assert_eq!(causes.len(), 3, "{a}");
        assert_eq!(causes[0], "crack", "{a}");
        assert!(
            a["cause"][0]["share"].as_f64().unwrap() > 0.5
                && a["evidence"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|e| e.as_str().unwrap().contains("crack: an own 2X")),
            "{a}"
        );
    }
    let first = raised
        .iter()
        .map(|a| a["end_s"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    // The crack appears at 10 % at 72 s and grows to 40 % by 100 s; its 2X leaves the
    // misalignment's scatter line, so it is alerted within 5 windows of appearing (measured: 84 s).
    assert!(first <= 72.0 + 5.0 * 4.0, "first alert at {first} s");
    // Windows: every published window accounted for, none lost.
    let windows = records(&results, "/windows");
    assert_eq!(
        windows.iter().filter(|w| w["status"] == "done").count(),
        40,
        "160 s of 4 s windows"
    );
    assert!(!records(&results, "/counters").is_empty());
    assert!(!run_files(&d.join("run"), FileKind::Raw).is_empty() && d.join("b.json").exists());
    // Consumers in other processes saw every alert, in order.
    std::thread::sleep(Duration::from_millis(800));
    kill9(&mut rs);
    let got: Vec<serde_json::Value> = rs_lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(got.len(), all.len(), "rotorwatch alerts: {got:?}");
    for (a, b) in got.iter().zip(&all) {
        assert_eq!(
            (a["sequence"].as_u64(), &a["kind"], &a["channel"]),
            (b["sequence"].as_u64(), &b["kind"], &b["channel"])
        );
        // The payload carries the first cause.
        assert_eq!(
            a["cause"].get(0).map(|c| &c["cause"]),
            b["cause"].get(0).map(|c| &c["cause"]),
            "{a}"
        );
    }
    if let (Some(mut c), Some(lines)) = (py_child, py_lines) {
        kill9(&mut c);
        let got: Vec<serde_json::Value> = lines
            .join()
            .unwrap()
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(got.len(), all.len(), "python consumer: {got:?}");
        for (a, b) in got.iter().zip(&all) {
            assert_eq!(
                (a["sequence"].as_u64(), &a["kind"], &a["window_seq"]),
                (b["sequence"].as_u64(), &b["kind"], &b["window_seq"])
            );
            assert_eq!(
                Some(&a["cause"]),
                b["cause"]
                    .get(0)
                    .map(|c| &c["cause"])
                    .or(Some(&serde_json::Value::Null)),
                "python consumer's cause: {a}"
            );
        }
    }
    // The crack's depth at the run's end (40 % since 100 s) from the twin's sensitivity table:
    // the 2X change of the last 5 windows against the baseline, both channels fitted.
    let e: serde_json::Value = serde_json::from_str(&ok_stdout(
        &bin()
            .args([
                "estimate",
                d.join("run").to_str().unwrap(),
                "--ensemble",
                "20",
                "--json",
            ])
            .output()
            .unwrap(),
    ))
    .unwrap();
    let depth = e["estimate"]["depth"].as_f64().unwrap();
    assert!(
        (depth - 0.4).abs() <= 0.05,
        "estimated depth {depth}: {}",
        e["estimate"]
    );
    assert!(
        e["estimate"]["lo"].as_f64().unwrap() <= 0.4
            && 0.4 <= e["estimate"]["hi"].as_f64().unwrap(),
        "{}",
        e["estimate"]
    );
    assert_eq!(e["channels"], serde_json::json!(["disk2_x", "disk2_y"]));
    // The report of this default run: figures exist, sizes sane, every link of index.html resolves.
    let rep = d.join("report");
    ok(&bin()
        .args([
            "report",
            d.join("run").to_str().unwrap(),
            "-o",
            rep.to_str().unwrap(),
        ])
        .output()
        .unwrap());
    let html = std::fs::read_to_string(rep.join("index.html")).unwrap();
    let links: Vec<&str> = html
        .split("src=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    for f in [
        "trend_disk2_x.png",
        "trend_disk2_y.png",
        "polar_steady_disk2_x.png",
        "waterfall_disk2_x.png",
        "scalograms_disk2_x.png",
        "imfs_disk2_x.png",
        "orbit_disk2.png",
        "orbit_1x_disk2.png",
    ] {
        assert!(links.contains(&f), "index.html links {f}: {links:?}");
    }
    for l in &links {
        let size = std::fs::metadata(rep.join(l))
            .unwrap_or_else(|_| panic!("{l} linked but missing"))
            .len();
        assert!((10_000..5_000_000).contains(&size), "{l}: {size} bytes");
        let head = std::fs::read(rep.join(l)).unwrap();
        assert_eq!(&head[1..4], b"PNG", "{l} is a PNG");
    }
    assert!(html.contains("raised"), "alerts table");
    assert!(
        html.contains("<th>cause (share of the evidence)</th>") && html.contains("\">crack "),
        "the alerts table ranks the causes"
    );
    assert!(
        html.contains("Verdict: DANGER")
            && html.contains("<h2>Windows</h2>")
            && html.contains("twin scenario 'default'"),
        "verdict, window table and run metadata"
    );
    browser_check(&rep);
    let _ = std::fs::remove_dir_all(&d);
}

/// The report page in headless Chromium (Debian's `chromium`): it renders, every image loads
/// (the page's own load handler counts them into `data-images-loaded`), and a screenshot is
/// taken. Skipped with a message where Chromium is absent, a failure when
/// ROTORWATCH_PEERS=required (CI installs it).
fn browser_check(rep: &Path) {
    let Some(chromium) = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).exists())
    else {
        assert!(
            std::env::var("ROTORWATCH_PEERS").as_deref() != Ok("required"),
            "ROTORWATCH_PEERS=required but Chromium is absent (apt-get install chromium)"
        );
        eprintln!("SKIPPED: headless Chromium absent (apt-get install chromium); the report page was not rendered");
        return;
    };
    let page = format!("file://{}", rep.join("index.html").display());
    let profile = rep.join("chromium-profile");
    let args = |extra: &[&str]| {
        let mut c = Command::new(chromium);
        c.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--allow-file-access-from-files",
            "--virtual-time-budget=10000",
            "--window-size=1280,2400",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(&page);
        c
    };
    let dom = args(&["--dump-dom"]).output().unwrap();
    let dom = String::from_utf8_lossy(&dom.stdout);
    let n = dom.matches("<img ").count();
    assert!(
        n >= 5 && dom.contains(&format!("data-images-loaded=\"{n}/{n}\"")),
        "every image of the page loads in Chromium ({n} images): {}",
        &dom[..dom.len().min(600)]
    );
    let shot = rep.join("screenshot.png");
    ok(&args(&[&format!("--screenshot={}", shot.display())])
        .output()
        .unwrap());
    let png = std::fs::read(&shot).expect("Chromium wrote the screenshot");
    assert!(
        png.len() > 20_000 && &png[1..4] == b"PNG",
        "a screenshot of the page: {} bytes",
        png.len()
    );
}

fn alert_key(a: &serde_json::Value) -> (String, String, String, u64, String) {
    (
        a["kind"].to_string(),
        a["level"].to_string(),
        a["channel"].to_string(),
        a["window_seq"].as_u64().unwrap(),
        format!("{:.6e}", a["amp_2x"].as_f64().unwrap()),
    )
}

#[test]
fn replay_of_a_simulated_recording_gives_the_live_alerts() {
    let d = dir("replay");
    let cfg = light_config(&d, "");
    let (sc, rec) = simulated(&d, 60.0, 36.0);
    let run = |name: &str, src: &[&str]| {
        let r = rig(name);
        let mut args = vec![
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &r,
        ];
        let out = d.join(name);
        let base = d.join(format!("{name}.json"));
        args.extend_from_slice(src);
        args.extend_from_slice(&[
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            base.to_str().unwrap(),
        ]);
        ok(&bin().args(&args).output().unwrap());
        alerts(&out.to_path_buf())
    };
    let live = run("live", &["--scenario", sc.to_str().unwrap()]);
    let replay = run("replayed", &["--replay", rec.to_str().unwrap()]);
    assert!(live.iter().any(|a| a["kind"] == "raised"), "{live:?}");
    let (l, r): (Vec<_>, Vec<_>) = (
        live.iter().map(alert_key).collect(),
        replay.iter().map(alert_key).collect(),
    );
    assert_eq!(l, r);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sigterm_mid_run_leaves_finished_readable_files() {
    let d = dir("sigterm");
    let cfg = light_config(&d, "");
    let r = rig("term");
    let daemon = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--pace",
            "realtime",
            "--rig",
            &r,
            "--out",
            d.join("run").to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    // Secure by default: no TCP or UDP socket listening (what `ss -ltnup` would list).
    assert_eq!(
        listening_sockets(daemon.id()),
        Vec::<String>::new(),
        "the default configuration opens no listener"
    );
    std::thread::sleep(Duration::from_secs(5));
    let t0 = Instant::now();
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    let out = daemon.wait_with_output().unwrap();
    let waited = t0.elapsed().as_secs_f64();
    let err = ok(&out);
    assert!(waited < 10.0, "exit {waited:.1} s after SIGTERM");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("stopped by signal"),
        "{err}"
    );
    let windows = records(&d.join("run"), "/windows");
    assert!(
        !windows.is_empty() && windows.len() < 40,
        "{} windows",
        windows.len()
    );
    let raw = run_files(&d.join("run"), FileKind::Raw);
    let n: usize = raw
        .iter()
        .map(|f| {
            RawReader::open(f)
                .unwrap()
                .map(|m| m.map(|_| 1).unwrap())
                .sum::<usize>()
        })
        .sum();
    assert!(n > 0);
    assert!(
        raw.iter()
            .all(|f| mcap::Summary::read(&std::fs::read(f).unwrap())
                .unwrap()
                .is_some()),
        "raw files finished"
    );
    assert!(d.join("b.json").exists(), "baseline saved on shutdown");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn kill9_then_restart_cleans_up_and_keeps_the_baseline() {
    let d = dir("kill9");
    let cfg = light_config(&d, "[daemon]\nbaseline_save_interval_s = 0.5\n");
    let sc = short_scenario(&d, 120.0, 1000.0);
    let r = rig("k9");
    let base = d.join("b.json");
    let args = |out: &str| scenario_run(&cfg, &sc, &r, &d.join(out), &base);
    let mut first = bin()
        .args(args("first"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the saved baseline holds both channels' learned band, then kill -9.
    let t0 = Instant::now();
    loop {
        let learned = std::fs::read_to_string(&base)
            .map(|t| t.matches("\"learned\": true").count())
            .unwrap_or(0);
        if learned >= 2 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "baseline never saved"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    kill9(&mut first);
    let out = bin().args(args("second")).output().unwrap();
    let err = ok(&out);
    assert!(
        err.contains("2 learned band(s)"),
        "restart loads the baseline: {err}"
    );
    let all = alerts(&d.join("second"));
    assert!(
        all.iter().all(|a| a["kind"] != "learned"),
        "nothing to learn again: {all:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// A band is saved when it is learned, not only on the periodic save: a kill -9 right after
/// learning, long before the first interval, keeps it.
#[test]
fn a_band_is_saved_when_learned_and_survives_a_kill9_before_the_periodic_save() {
    let d = dir("savelearned");
    let cfg = light_config(&d, "[daemon]\nbaseline_save_interval_s = 3600.0\n");
    let sc = short_scenario(&d, 120.0, 1000.0);
    let r = rig("sl");
    let base = d.join("b.json");
    let log = d.join("daemon.log");
    let mut args = scenario_run(&cfg, &sc, &r, &d.join("run"), &base);
    args[6] = "realtime".into();
    let mut daemon = bin()
        .args(&args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    wait_for_text(&log, "baseline learned", 90.0);
    // The save follows the learned alert within the same loop turn; give the disk a moment.
    let t0 = Instant::now();
    while std::fs::read_to_string(&base).map_or(0, |t| t.matches("\"learned\": true").count()) == 0
    {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the learned band was not saved at once"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    kill9(&mut daemon);
    let saved = std::fs::read_to_string(&base).unwrap();
    assert!(saved.contains("\"learned\": true"), "{saved}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn nan_and_silent_channels_turn_not_ok_not_alerts() {
    let d = dir("notok");
    let cfg = light_config(&d, "");
    let (_, rec) = simulated(&d, 48.0, 1000.0);
    // Damage a copy: disk2_x turns NaN from 36 s, disk2_y goes silent from 36 s.
    let bad = d.join("bad.mcap");
    rewrite(&rec, &bad, |block| {
        if block.first_sample_time_ns >= 36_000_000_000 {
            let v = if block.sensor == "disk2_x" {
                f32::NAN
            } else if block.sensor == "disk2_y" {
                0.0
            } else {
                1.0
            };
            block.samples.iter_mut().for_each(|s| *s = v);
        }
    });
    let r = rig("nan");
    let out = d.join("run");
    run_replay(&cfg, &bad, &r, &out, &d.join("b.json"));
    let all = alerts(&out.to_path_buf());
    let not_ok: Vec<_> = all
        .iter()
        .filter(|a| a["kind"] == "not_ok")
        .map(|a| a["channel"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        not_ok,
        vec!["disk2_x".to_string(), "disk2_y".to_string()],
        "{all:?}"
    );
    assert!(all.iter().all(|a| a["kind"] != "raised"), "{all:?}");
    let tracker = records(&out.to_path_buf(), "/tracker/disk2_x");
    let reason = tracker.last().unwrap()["quality"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(reason.contains("non-finite"), "{reason}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_panicking_or_stalled_worker_is_recorded_and_replaced() {
    let d = dir("faults");
    let cfg = light_config(&d, "stall_timeout_s = 2.0\n");
    let sc = short_scenario(&d, 40.0, 1000.0);
    let r = rig("flt");
    let out = d.join("run");
    let o = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &r,
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .env("ROTORWATCH_FAULT", "panic@2,stall@5")
        .output()
        .unwrap();
    let err = ok(&o);
    let windows = records(&out.to_path_buf(), "/windows");
    let failed: Vec<_> = windows.iter().filter(|w| w["status"] == "failed").collect();
    assert_eq!(failed.len(), 2, "{windows:?}");
    assert!(
        failed[0]["reason"].as_str().unwrap().contains("panicked"),
        "{:?}",
        failed[0]
    );
    assert!(
        failed[1]["reason"].as_str().unwrap().contains("stalled"),
        "{:?}",
        failed[1]
    );
    assert_eq!(
        windows.iter().filter(|w| w["status"] == "done").count(),
        8,
        "the other windows analysed: {err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// `analysis.ridge` reaches the workers: on a recording with impacts, the median ridge's 2X
/// stays with the same run's 2X without impacts, where the mean's takes the rings in.
#[test]
fn median_ridge_from_the_config_reads_past_impacts_in_the_daemon() {
    let d = dir("ridge");
    let sc = |impacts: bool| {
        let p = d.join(format!("imp{impacts}.toml"));
        std::fs::write(&p, format!("name = \"imp\"\nseed = 4\nduration_s = 24.0\n[speed]\nrpm = 2000.0\n[interference.impacts]\nenabled = {impacts}\nrate_hz = 1.0\n")).unwrap();
        let rec = d.join(format!("imp{impacts}.mcap"));
        ok(&bin()
            .args(["simulate", p.to_str().unwrap(), "-o", rec.to_str().unwrap()])
            .output()
            .unwrap());
        rec
    };
    let (clean, hit) = (sc(false), sc(true));
    let amp_2x = |cfg: &Path, rec: &Path, name: &str| -> Vec<f64> {
        let out = d.join(name);
        run_replay(cfg, rec, &rig(name), &out, &d.join(format!("{name}.json")));
        records(&out.to_path_buf(), "/tracker/disk2_y")
            .iter()
            .map(|r| r["amp_2x"].as_f64().unwrap())
            .collect()
    };
    let (mean_cfg, median_cfg) = (
        light_config(&d, ""),
        light_config_as(&d, "median.toml", "ridge = \"median\"\n", ""),
    );
    let truth = amp_2x(&median_cfg, &clean, "truth");
    let (mean, median) = (
        amp_2x(&mean_cfg, &hit, "mean"),
        amp_2x(&median_cfg, &hit, "median"),
    );
    assert_eq!((truth.len(), mean.len(), median.len()), (6, 6, 6));
    let err = |v: &[f64]| {
        v.iter()
            .zip(&truth)
            .map(|(a, t)| (a / t - 1.0).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        err(&median) < 0.15 && err(&mean) > 2.0 * err(&median),
        "2X vs no impacts: median {median:?}, mean {mean:?}, truth {truth:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn cwru_recordings_replay_end_to_end() {
    for (name, de) in [
        ("normal_0_97.mat", "X097_DE"),
        ("48k_Drive_End_IR007_0_109.mat", "X109_DE"),
    ] {
        let src = common::root().join("../shared/data/cwru").join(name);
        if !src.exists() {
            eprintln!(
                "SKIPPED: {} is absent (CWRU data is present in CI and development checkouts only)",
                src.display()
            );
            return;
        }
        let d = dir(&format!("cwru{de}"));
        let rec = d.join("cwru.mcap");
        ok(&bin()
            .args([
                "import",
                src.to_str().unwrap(),
                "--input-rate",
                "48000",
                "--units",
                "g",
                "-o",
                rec.to_str().unwrap(),
            ])
            .output()
            .unwrap());
        let cfg = d.join("cwru.toml");
        std::fs::write(&cfg, format!("[window]\nchannels = [\"{de}\"]\nlength_s = 2.0\nhop_s = 1.0\n[workers]\ncount = 1\n")).unwrap();
        let out = d.join("run");
        let r = rig(&de[..4]);
        run_replay(&cfg, &rec, &r, &out, &d.join("b.json"));
        let windows = records(&out.to_path_buf(), "/windows");
        // 5.08 s in 2 s windows every 1 s: 4 windows, all analysed.
        assert_eq!(windows.len(), 4, "{windows:?}");
        assert!(windows.iter().all(|w| w["status"] == "done"), "{windows:?}");
        let orders = records(&out.to_path_buf(), &format!("/orders/{de}"));
        assert!(orders
            .iter()
            .all(|o| (o["speed_rpm"].as_f64().unwrap() - 1796.0).abs() < 1.0));
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn every_config_file_validates_and_check_config_names_bad_keys() {
    let root = common::root();
    // Every daemon configuration in the repository.
    for e in std::fs::read_dir(root.join("config"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "toml"))
    {
        let o = bin()
            .args(["check-config", e.path().to_str().unwrap()])
            .output()
            .unwrap();
        let text = ok_stdout(&o);
        assert!(
            text.contains("shaft displacement") && text.contains("housing sensor"),
            "check-config says how each sensor kind is judged: {text}"
        );
    }
    let c = rotorwatch::config::DaemonConfig::load(&root.join("config/rotorwatch.toml")).unwrap();
    assert_eq!(
        c,
        rotorwatch::config::DaemonConfig::default(),
        "the documented file shows the defaults"
    );
    let d = dir("check");
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "[workers]\nqueue_windows = 0\n").unwrap();
    let o = bin()
        .args(["check-config", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("workers.queue_windows") && err.contains("bad.toml"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Every numeric key at both ends of its documented range: check-config accepts it and the
/// daemon starts, runs a short replay (or is stopped by SIGTERM after 20 s) and exits 0 with
/// finished files. Values that once passed check-config and then aborted or hung at start-up
/// are exactly what this catches. Two runs at a time (2 cores), each with one worker.
#[test]
fn the_daemon_runs_at_both_ends_of_every_documented_range() {
    let d = dir("extremes");
    let (_, rec) = simulated(&d, 10.0, 1000.0);
    let base = "[analysis]\nensemble = 20\nscalograms = false\n[workers]\ncount = 1\n";
    // Each key at each end on its own, except the sections whose keys only judge transients
    // (this steady replay has none): all of a section's keys at one end together, one run per
    // end (check-config and the unit tests take each alone).
    let grouped = ["transient."];
    let ranges = rotorwatch::config::RANGES;
    let mut cases: Vec<(String, f64, String)> = ranges
        .iter()
        .filter(|r| !grouped.iter().any(|g| r.key.starts_with(g)))
        .flat_map(|r| {
            [r.min, r.max].map(|v| {
                (
                    r.key.to_string(),
                    v,
                    rotorwatch::config::extremes::with_key(base, r.key, v, r.integer),
                )
            })
        })
        .collect();
    for g in grouped {
        for max in [false, true] {
            let mut t: toml::Table = toml::from_str(base).unwrap();
            for r in ranges.iter().filter(|r| r.key.starts_with(g)) {
                let v = if max { r.max } else { r.min };
                let (section, name) = r.key.split_once('.').unwrap();
                let value = if r.integer {
                    toml::Value::Integer(v as i64)
                } else {
                    toml::Value::Float(v)
                };
                t.entry(section)
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                    .as_table_mut()
                    .unwrap()
                    .insert(name.into(), value);
            }
            cases.push((
                format!("{g}* at their {}", if max { "maxima" } else { "minima" }),
                if max { 1.0 } else { 0.0 },
                toml::to_string(&t).unwrap(),
            ));
        }
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some((key, v, text)) = cases.get(i) else { break };
                let c = d.join(format!("c{i}"));
                std::fs::create_dir_all(&c).unwrap();
                let cfg = c.join("cfg.toml");
                // With a key at an end, the light base's own value of it gives way.
                std::fs::write(&cfg, text).unwrap();
                let check = bin().args(["check-config", cfg.to_str().unwrap()]).output().unwrap();
                if !check.status.success() {
                    failures.lock().unwrap().push(format!("{key} = {v}: check-config refuses: {}", String::from_utf8_lossy(&check.stderr)));
                    continue;
                }
                let log = c.join("log");
                let mut child = bin()
                    .args(["run", "--config", cfg.to_str().unwrap(), "--replay", rec.to_str().unwrap(), "--pace", "max", "--rig", &rig(&format!("x{i}")), "--out", c.join("run").to_str().unwrap(), "--baseline", c.join("b.json").to_str().unwrap()])
                    .stdout(Stdio::null())
                    .stderr(std::fs::File::create(&log).unwrap())
                    .spawn()
                    .unwrap();
                let t0 = std::time::Instant::now();
                let mut termed = false;
                let status = loop {
                    if let Some(st) = child.try_wait().unwrap() {
                        break st;
                    }
                    if !termed && t0.elapsed().as_secs_f64() > 20.0 {
                        // SAFETY: kill(2) on our child's pid.
                        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                        termed = true;
                    }
                    if t0.elapsed().as_secs_f64() > 90.0 {
                        kill9(&mut child);
                        break child.wait().unwrap();
                    }
                    std::thread::sleep(std::time::Duration::from_millis(50));
                };
                let text = std::fs::read_to_string(&log).unwrap_or_default();
                let finished = files_of(&c.join("run"), FileKind::Results).is_ok_and(|fs| fs.iter().all(|f| std::fs::read(f).ok().is_some_and(|b| mcap::Summary::read(&b).ok().flatten().is_some())));
                // A free-space floor above what this disk has is a named refusal at start-up,
                // before any file is made; every other end runs.
                if key == "recording.min_free_bytes" && *v > 1e12 {
                    if status.code() != Some(1) || !text.contains("less than recording.min_free_bytes") || c.join("run").exists() {
                        failures.lock().unwrap().push(format!("{key} = {v}: exit {status:?}, expected the named refusal\n{text}"));
                    }
                    continue;
                }
                if !status.success() || !finished || text.contains("panicked") {
                    failures.lock().unwrap().push(format!("{key} = {v}: exit {status:?}, results finished: {finished}, SIGTERM: {termed}\n{}", text.lines().rev().take(8).collect::<Vec<_>>().join("\n")));
                } else {
                    eprintln!("{key} = {v}: ok in {:.1} s{}", t0.elapsed().as_secs_f64(), if termed { " (stopped by SIGTERM)" } else { "" });
                }
            });
        }
    });
    let f = failures.into_inner().unwrap();
    assert!(
        f.is_empty(),
        "{} of {} ends fail:\n{}",
        f.len(),
        cases.len(),
        f.join("\n\n")
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn systemd_unit_verifies_where_systemd_analyze_exists() {
    let unit = common::root().join("deploy/rotorwatch.service");
    let text = std::fs::read_to_string(&unit).unwrap();
    // The service's own config validates, and names the shipped iceoryx2 config and the runtime one.
    let cfg = common::root().join("deploy/rotorwatch.toml");
    ok(&bin()
        .args(["check-config", cfg.to_str().unwrap()])
        .output()
        .unwrap());
    let c = std::fs::read_to_string(&cfg).unwrap();
    assert!(
        c.contains("/etc/rotorwatch/iceoryx2.toml") && c.contains("/run/rotorwatch/iceoryx2.toml"),
        "{c}"
    );
    for key in [
        "ExecStart=",
        "User=rotorwatch",
        "Restart=",
        "--config",
        "RuntimeDirectory=rotorwatch",
        "StateDirectory=rotorwatch",
        "PrivateTmp=true",
        "UMask=0027",
        "RestrictAddressFamilies=AF_UNIX",
        "MemoryMax=",
    ] {
        assert!(text.contains(key), "unit lacks {key}");
    }
    match Command::new("systemd-analyze").arg("--version").output() {
        Ok(o) if o.status.success() => {
            let o = Command::new("systemd-analyze")
                .args(["verify", unit.to_str().unwrap()])
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            // The binary path need not exist on the test host; anything else is a unit error.
            let real: Vec<&str> = err
                .lines()
                .filter(|l| !l.contains("/usr/local/bin/rotorwatch") && !l.trim().is_empty())
                .collect();
            assert!(real.is_empty(), "systemd-analyze verify: {err}");
            // The hardening, as systemd scores it (0 safe .. 10 exposed): at most 3.0.
            let o = Command::new("systemd-analyze")
                .args(["security", "--offline=true", unit.to_str().unwrap()])
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&o.stdout);
            let level: f64 = text
                .lines()
                .find_map(|l| l.split("exposure level for rotorwatch.service: ").nth(1))
                .and_then(|r| r.split_whitespace().next())
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("no exposure level: {text}"));
            eprintln!("systemd-analyze security: {level}");
            assert!(level <= 3.0, "exposure {level} > 3.0:\n{text}");
        }
        _ => eprintln!("SKIPPED: systemd-analyze is not installed; unit checked for its keys only"),
    }
}

/// A copy of a raw recording with each sample block changed by `f` (topics follow the sensor).
fn rewrite(src: &Path, dst: &Path, f: impl FnMut(&mut SampleBlock)) {
    rewrite_all(src, dst, f, |_| {});
}

/// [`rewrite`], each speed sample changed by `g` too.
fn rewrite_all(
    src: &Path,
    dst: &Path,
    mut f: impl FnMut(&mut SampleBlock),
    mut g: impl FnMut(&mut rotorwatch::recording::SpeedSample),
) {
    let mut w = RawWriter::create(dst).unwrap();
    let mut ids = BTreeMap::new();
    let speed = w.add_speed("/speed").unwrap();
    for m in RawReader::open(src).unwrap() {
        match m.unwrap() {
            RawMessage::Block { mut block, .. } => {
                f(&mut block);
                let id = *ids.entry(block.sensor.clone()).or_insert_with(|| {
                    w.add_samples(
                        &format!("/{}", block.sensor),
                        &BTreeMap::from([
                            ("sensor".into(), block.sensor.clone()),
                            ("units".into(), block.units.clone()),
                        ]),
                    )
                    .unwrap()
                });
                w.write_block(id, &block).unwrap();
            }
            RawMessage::Speed { speed: mut s, .. } => {
                g(&mut s);
                w.write_speed(speed, 0, &s).unwrap()
            }
        }
    }
    w.finish().unwrap();
}

/// Speed readings no shaft gives (1e308 rpm, infinite, NaN, negative), without keyphasor
/// marks: the run finishes with its files, the windows are judged without a speed, and the log
/// names the reading (unbounded, 1e308 rpm would plan ~1e306 speed marks per window).
#[test]
fn speed_readings_no_shaft_gives_are_named_and_memory_stays_bounded() {
    let d = dir("badspeed");
    let (_, rec) = simulated(&d, 12.0, 1000.0);
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "[analysis]\nensemble = 20\nscalograms = false\n[workers]\ncount = 1\n[source]\nkeyphasor = false\n").unwrap();
    for (tag, v) in [
        ("huge", 1e308),
        ("inf", f64::INFINITY),
        ("nan", f64::NAN),
        ("neg", -3000.0),
    ] {
        let bad = d.join(format!("{tag}.mcap"));
        rewrite_all(
            &rec,
            &bad,
            |_| {},
            |s| {
                s.speed_rpm = v;
                s.keyphasor_times_ns.clear();
            },
        );
        let out = d.join(format!("run_{tag}"));
        let err = ok(&bin()
            .args([
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--replay",
                bad.to_str().unwrap(),
                "--pace",
                "max",
                "--rig",
                &rig(tag),
                "--out",
                out.to_str().unwrap(),
                "--baseline",
                d.join(format!("{tag}.json")).to_str().unwrap(),
            ])
            .output()
            .unwrap());
        assert!(err.contains("is not a shaft's"), "{tag}: {err}");
        let windows = records(&out, "/windows");
        assert!(
            !windows.is_empty(),
            "{tag}: the results file is finished and holds the windows"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// A copy of a raw recording with its channels renamed (so two recordings share channel names).
fn renamed(src: &Path, dst: &Path, map: &[(&str, &str)]) {
    rewrite(src, dst, |block| {
        if let Some((_, to)) = map.iter().find(|(f, _)| *f == block.sensor) {
            block.sensor = to.to_string();
        }
    });
}

/// The twelve CWRU recordings (file, variable prefix, the part that is damaged).
const CWRU: [(&str, &str, Option<&str>); 12] = [
    ("normal_0_97.mat", "X097", None),
    ("48k_Drive_End_IR007_0_109.mat", "X109", Some("inner_race")),
    ("48k_Drive_End_IR014_0_174.mat", "X173", Some("inner_race")),
    ("48k_Drive_End_IR021_0_213.mat", "X213", Some("inner_race")),
    (
        "48k_Drive_End_B007_0_122.mat",
        "X122",
        Some("rolling_element"),
    ),
    (
        "48k_Drive_End_B014_0_189.mat",
        "X189",
        Some("rolling_element"),
    ),
    (
        "48k_Drive_End_B021_0_226.mat",
        "X226",
        Some("rolling_element"),
    ),
    (
        "48k_Drive_End_OR007@6_0_135.mat",
        "X135",
        Some("outer_race"),
    ),
    (
        "48k_Drive_End_OR014@6_0_201.mat",
        "X201",
        Some("outer_race"),
    ),
    (
        "48k_Drive_End_OR021@6_0_238.mat",
        "X238",
        Some("outer_race"),
    ),
    (
        "48k_Drive_End_OR007@3_0_148.mat",
        "X148",
        Some("outer_race"),
    ),
    (
        "48k_Drive_End_OR007@12_0_161.mat",
        "X161",
        Some("outer_race"),
    ),
];

/// One CWRU replay's verdicts: crack alerts, the parts its bearing alerts named (None: part
/// unclear), and per window the part it named (None: detected, part unclear; windows that
/// saw no defect are left out).
struct CwruVerdict {
    raised: usize,
    explained: usize,
    alerts: Vec<Option<String>>,
    windows: usize,
    named: Vec<Option<String>>,
    /// Windows with impacts alone (no family over its threshold).
    impacts: usize,
}

/// Imports `file` (its DE and FE accelerometers, in g) as if recorded at `input_rate` Hz
/// (48000: as it was; less: played slower, every frequency scaled down) at `rpm`, and replays
/// it with `cfg` against `base`.
fn cwru_replay(
    d: &Path,
    cfg: &Path,
    base: &Path,
    file: &str,
    var: &str,
    input_rate: u32,
    rpm: Option<f64>,
) -> CwruVerdict {
    let root = common::root().join("../shared/data/cwru");
    let tag = format!(
        "{var}_{input_rate}_{}",
        cfg.file_stem().unwrap().to_string_lossy()
    );
    let rec = d.join(format!("{tag}.mcap"));
    let mut import = bin();
    import.args([
        "import",
        root.join(file).to_str().unwrap(),
        "--input-rate",
        &input_rate.to_string(),
        "--units",
        "g",
        "--channel",
        &format!("DE={var}_DE_time"),
        "--channel",
        &format!("FE={var}_FE_time"),
        "-o",
        rec.to_str().unwrap(),
    ]);
    if let Some(r) = rpm {
        import.args(["--rpm", &format!("{r:.1}")]);
    }
    ok(&import.output().unwrap());
    let out = d.join(format!("run_{tag}"));
    let log = run_replay(cfg, &rec, &rig("cwf"), &out, base);
    assert!(
        log.contains("Channel DE (g): housing sensor"),
        "the run's first lines say how DE is judged: {log}"
    );
    let all = alerts(&out);
    let kind = |k: &str| all.iter().filter(|a| a["kind"] == k).count();
    let bearing = records(&out, "/bearing/DE");
    for (t, b) in records(&out, "/tracker/DE").iter().zip(&bearing) {
        eprintln!("{file} {input_rate} Hz window: 2X {:.4} g (baseline {:.4} g), line {}, level {}; bearing {} {}, named {}, impulsive {} (kurtosis {:.2}, band SK {:.2}): {}", t["amp_2x"], t["baseline_2x"], t["line_2x"], t["level"], b["level"], b["defect"], b["named"], b["impulsive"], b["kurtosis"], b["band_kurtosis"], b["unclear"]);
    }
    for a in all.iter().filter(|a| a["kind"] != "learning") {
        eprintln!("{file} {input_rate} Hz alert: {}", a["message"]);
    }
    CwruVerdict {
        raised: kind("raised"),
        explained: kind("explained"),
        alerts: all
            .iter()
            .filter(|a| a["kind"] == "bearing")
            .map(|a| a["defect"].as_str().map(String::from))
            .collect(),
        windows: bearing.len(),
        impacts: bearing.iter().filter(|b| b["impacts"] == true).count(),
        named: bearing
            .iter()
            .filter(|b| !b["defect"].is_null())
            .map(|b| b["named"].as_str().map(String::from))
            .collect(),
    }
}

/// Every CWRU recording against a baseline learned on the healthy recording of the same rig and
/// speed, 2 s windows every 0.5 s (1 s every 0.25 s for a recording shorter than 2 s), the SKF
/// 6205's geometry; then each fault played a sixth slower (1497 rpm) against that 1796 rpm
/// baseline, where no band was learned. A bearing fault is never a crack alert, a bearing
/// alert never names a wrong part (the part, or "part unclear"), and no window names a wrong
/// part either. The healthy file raises nothing.
#[test]
fn cwru_bearing_faults_against_a_healthy_baseline() {
    let root = common::root().join("../shared/data/cwru");
    if CWRU.iter().any(|f| !root.join(f.0).exists()) {
        eprintln!("SKIPPED: CWRU data absent (present in CI and development checkouts only)");
        return;
    }
    let d = dir("cwrufault");
    let cfg = |len_s: f64| {
        let p = d.join(format!("w{}.toml", (len_s * 1000.0) as u32));
        std::fs::write(&p, format!("[window]\nchannels = [\"DE\"]\nlength_s = {len_s}\nhop_s = {}\n[tracker]\nlearn_windows = 4\n[workers]\ncount = 1\n[bearing]\nballs = 9\nball_diameter_m = 0.00794\npitch_diameter_m = 0.03904\ncontact_angle_deg = 0.0\n", len_s / 4.0)).unwrap();
        p
    };
    let (long, short) = (cfg(2.0), cfg(1.0));
    let (base_long, base_short) = (d.join("b2.json"), d.join("b1.json"));
    let mut table = Vec::new();
    for (file, var, want) in CWRU {
        // IR014's recording holds 1.33 s: a 2 s window never fills.
        let (c, b) = if file.contains("IR014") {
            (&short, &base_short)
        } else {
            (&long, &base_long)
        };
        if want.is_none() {
            let v = cwru_replay(&d, &short, &base_short, file, var, 48000, None);
            assert_eq!((v.raised, v.alerts.len()), (0, 0), "{file}: healthy");
        }
        let speeds: &[(u32, Option<f64>)] = if want.is_none() {
            &[(48000, None)]
        } else {
            &[(48000, None), (40000, Some(1496.7))]
        };
        for &(rate, rpm) in speeds {
            let base_run = d.join(format!("b_{var}_{rate}.json"));
            std::fs::copy(b, &base_run).ok();
            let base_run = if want.is_none() { b.clone() } else { base_run };
            let v = cwru_replay(&d, c, &base_run, file, var, rate, rpm);
            let right = |p: &Option<String>| p.is_none() || p.as_deref() == want;
            assert_eq!(
                v.raised, 0,
                "{file} at {rate} Hz: a bearing fault is not a crack"
            );
            assert!(
                v.alerts.iter().all(right),
                "{file} at {rate} Hz: a bearing alert named another part: {:?}",
                v.alerts
            );
            assert!(
                v.named.iter().all(right),
                "{file} at {rate} Hz: a window named another part: {:?}",
                v.named
            );
            let named = v.named.iter().filter(|p| p.is_some()).count();
            table.push(format!(
                "| {file} | {} rpm{} | {} | {} | {named} | {} | {} | {} | {} |",
                if rate == 48000 { "1796" } else { "1497" },
                if rate == 48000 { "" } else { " (no band)" },
                v.windows,
                v.named.len(),
                v.named.len() - named,
                v.impacts,
                match v.alerts.first() {
                    None => "none".to_string(),
                    Some(None) => "part unclear".into(),
                    Some(Some(p)) => p.clone(),
                },
                v.explained
            ));
            if want.is_none() {
                assert!(v.alerts.is_empty(), "{file}: healthy, yet {:?}", v.alerts);
            }
            // OR014@6's lines stay under their thresholds; its impacts raise the alert.
            if rate == 48000 && var == "X201" {
                assert_eq!(
                    v.alerts.first(),
                    Some(&None),
                    "{file}: impacts alone, part unclear"
                );
            }
            // The clear cases stay named at the recorded speed.
            if rate == 48000 && ["X109", "X213", "X135", "X238", "X148"].contains(&var) {
                assert_eq!(
                    v.alerts.first().cloned().flatten().as_deref(),
                    want,
                    "{file}"
                );
            }
        }
    }
    eprintln!("| file | speed | windows | windows with defect lines | named right | part unclear | impacts alone | first bearing alert | crack rises given to the bearing |");
    for row in &table {
        eprintln!("{row}");
    }
    // The report plots the first bearing alert's envelope spectrum with the defect orders.
    let page = d.join("report_X135");
    ok(&bin()
        .args([
            "report",
            d.join("run_X135_48000_w2000").to_str().unwrap(),
            "--out",
            page.to_str().unwrap(),
        ])
        .output()
        .unwrap());
    assert!(
        page.join("envelope.png").exists(),
        "{:?}",
        std::fs::read_dir(&page)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect::<Vec<_>>()
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Issue 19: accelerometer recordings (CWRU, in g) need no channel list: with no displacement
/// channel every channel is analysed, in its own units; the baseline is learned and reported in
/// g, and the inner-race fault raises no crack alert on either accelerometer.
#[test]
fn cwru_accelerometers_run_in_g_without_a_channel_list() {
    let root = common::root().join("../shared/data/cwru");
    let files = [
        ("normal_0_97.mat", "X097"),
        ("48k_Drive_End_IR007_0_109.mat", "X109"),
    ];
    if files.iter().any(|f| !root.join(f.0).exists()) {
        eprintln!("SKIPPED: CWRU data absent (present in CI and development checkouts only)");
        return;
    }
    let d = dir("cwrug");
    let cfg = d.join("cwru.toml");
    std::fs::write(&cfg, "[window]\nlength_s = 2.0\nhop_s = 0.5\n[tracker]\nlearn_windows = 4\n[workers]\ncount = 1\n[bearing]\nballs = 9\nball_diameter_m = 0.00794\npitch_diameter_m = 0.03904\ncontact_angle_deg = 0.0\n").unwrap();
    let base = d.join("b.json");
    let r = rig("cwg");
    for (file, var) in files {
        let orig = d.join(format!("{var}_orig.mcap"));
        ok(&bin()
            .args([
                "import",
                root.join(file).to_str().unwrap(),
                "--input-rate",
                "48000",
                "--units",
                "g",
                "-o",
                orig.to_str().unwrap(),
            ])
            .output()
            .unwrap());
        // One rig: the fault file's accelerometers judged against the healthy file's baseline.
        let rec = d.join(format!("{var}.mcap"));
        renamed(
            &orig,
            &rec,
            &[(&format!("{var}_DE"), "DE"), (&format!("{var}_FE"), "FE")],
        );
        let out = d.join(format!("run_{var}"));
        run_replay(&cfg, &rec, &r, &out, &base);
        let all = alerts(&out);
        let analysed: Vec<String> = all
            .iter()
            .filter(|a| a["kind"] == "learning")
            .map(|a| a["channel"].as_str().unwrap().to_string())
            .collect();
        if var == "X097" {
            assert!(
                analysed.iter().any(|c| c == "DE") && analysed.iter().any(|c| c == "FE"),
                "every accelerometer is analysed: {all:?}"
            );
            let learned: Vec<&str> = all
                .iter()
                .filter(|a| a["kind"] == "learned")
                .map(|a| a["message"].as_str().unwrap())
                .collect();
            assert!(
                learned.len() >= 2
                    && learned
                        .iter()
                        .all(|m| m.contains(" g at ") && !m.contains("um")),
                "the baseline in g: {learned:?}"
            );
        }
        let tracker = records(&out, "/tracker/DE");
        assert!(
            !tracker.is_empty() && tracker.iter().all(|t| t["units"] == "g"),
            "{file}: DE records carry g"
        );
        // The drive-end accelerometer sits at the faulted bearing: the fault is no crack there.
        // (The healthy file is 5 s long, so its baseline is 4 overlapping windows, 3.5 s; on the
        // fan-end accelerometer, whose 2X ridge coherence sits at the 0.5 floor, that baseline
        // is too narrow and raises within the healthy file itself: said in issue 19's note.)
        assert_eq!(
            all.iter()
                .filter(|a| a["kind"] == "raised" && a["channel"] == "DE")
                .count(),
            0,
            "{file}: no crack alert at the drive end: {all:?}"
        );
    }
    let page = d.join("report");
    ok(&bin()
        .args([
            "report",
            d.join("run_X097").to_str().unwrap(),
            "--out",
            page.to_str().unwrap(),
        ])
        .output()
        .unwrap());
    let html = std::fs::read_to_string(page.join("index.html")).unwrap();
    assert!(
        html.contains(" g</td>") && !html.contains("um</td>"),
        "the report's table is in g: {html}"
    );
    // Integrated to velocity before the analysis: judged and printed in mm/s, and the raw FFT's
    // 2X of the integral is the g run's 2X divided by 2 pi f2, window by window.
    let cfg_v = d.join("cwru_v.toml");
    std::fs::write(
        &cfg_v,
        format!(
            "{}[analysis]\nintegrate = \"velocity\"\nintegrate_highpass_hz = 10.0\n",
            std::fs::read_to_string(&cfg).unwrap()
        ),
    )
    .unwrap();
    let out = d.join("run_X097_v");
    run_replay(&cfg_v, &d.join("X097.mcap"), &r, &out, &d.join("b_v.json"));
    let learned: Vec<String> = alerts(&out)
        .iter()
        .filter(|a| a["kind"] == "learned")
        .map(|a| a["message"].as_str().unwrap().to_string())
        .collect();
    assert!(
        !learned.is_empty() && learned.iter().all(|m| m.contains(" mm/s at ")),
        "the baseline in mm/s: {learned:?}"
    );
    let (g, v) = (
        records(&d.join("run_X097"), "/tracker/DE"),
        records(&out, "/tracker/DE"),
    );
    assert_eq!(g.len(), v.len());
    for (g, v) in g.iter().zip(&v) {
        assert_eq!(v["units"], "m/s");
        let f2 = 2.0 * g["rpm"].as_f64().unwrap() / 60.0;
        let want = g["fft_2x"].as_f64().unwrap() * 9.80665 / (std::f64::consts::TAU * f2);
        assert!(
            (v["fft_2x"].as_f64().unwrap() / want - 1.0).abs() < 0.02,
            "2X velocity {} against {want} m/s",
            v["fft_2x"]
        );
    }
    assert!(
        !records(&out, "/bearing/DE").is_empty(),
        "the bearing envelope still reads the accelerometer"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// The twin's outer-race defect appearing after the baseline: the housing accelerometer's
/// envelope names it and no crack alert follows; with a 20 % crack appearing later on the
/// same rig, the crack alert still comes within M of N windows of its onset.
#[test]
fn twin_bearing_defect_is_named_and_a_crack_beside_it_is_still_found() {
    let d = dir("twinbearing");
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "[window]\nchannels = [\"disk2_x\", \"disk2_y\", \"bearing2_accel_y\"]\n[analysis]\nensemble = 20\nscalograms = false\n[workers]\ncount = 2\n").unwrap();
    let r = rig("twb");
    let scenario = |name: &str| common::root().join("config/scenarios").join(name);
    let run = |name: &str, out: &str| {
        let out = d.join(out);
        ok(&bin()
            .args(scenario_run(
                &cfg,
                &scenario(name),
                &r,
                &out,
                &d.join(format!("{name}.json")),
            ))
            .output()
            .unwrap());
        alerts(&out.to_path_buf())
    };
    let a = run("bearing_outer_2000.toml", "outer");
    let bearing: Vec<_> = a.iter().filter(|a| a["kind"] == "bearing").collect();
    assert_eq!(bearing.len(), 1, "{a:?}");
    assert_eq!(
        (
            bearing[0]["defect"].as_str(),
            bearing[0]["channel"].as_str()
        ),
        (Some("outer_race"), Some("bearing2_accel_y")),
        "{a:?}"
    );
    // Onset at 60 s: window 15 (60-64 s) is the first with the defect; M = 2 of N = 3.
    assert!(
        (15..=17).contains(&bearing[0]["window_seq"].as_u64().unwrap()),
        "{:?}",
        bearing[0]
    );
    assert!(
        !a.iter().any(|a| a["kind"] == "raised"),
        "no crack alert: {a:?}"
    );
    let b = run("bearing_outer_crack20_2000.toml", "both");
    assert!(
        b.iter()
            .any(|a| a["kind"] == "bearing" && a["defect"] == "outer_race"),
        "{b:?}"
    );
    // Crack at 84 s: window 21 is the first cracked; raised by its second judged window.
    let first_raise = b
        .iter()
        .filter(|a| a["kind"] == "raised" && a["channel"] != "bearing2_accel_y")
        .map(|a| a["window_seq"].as_u64().unwrap())
        .min();
    assert_eq!(first_raise, Some(22), "{b:?}");
    let raise = b.iter().find(|a| a["kind"] == "raised").unwrap();
    assert!(
        raise["evidence"][0]
            .as_str()
            .unwrap()
            .starts_with("2X line"),
        "a crack alert says what it rests on: {raise}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Issue 19: the first healthy run-up (and coast-down) is learned as the transient baseline; a
/// cracked one departs from it with a `transient` alert naming the 2X near half the first
/// critical speed; a healthy one with another seed raises nothing. No steady band is judged on
/// the way.
#[test]
fn run_ups_and_coast_downs_are_judged_against_the_healthy_one() {
    let d = dir("transients");
    let cfg = light_config(&d, "");
    let r = rig("tr");
    let scenario = |name: &str| {
        common::root()
            .join("config/scenarios")
            .join(format!("{name}.toml"))
    };
    // The first forward critical from the twin's own modal analysis (`twin modes`).
    let modes = String::from_utf8(bin().args(["twin", "modes"]).output().unwrap().stdout).unwrap();
    let critical: f64 = modes
        .lines()
        .find(|l| l.contains("mode 1  forward:"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|v| v.trim().trim_end_matches(" rpm").parse().ok())
        .expect("twin modes prints the first forward critical");
    for (dir, healthy, cracked, seed) in [
        ("run-up", "runup_healthy", "runup_crack40", 23),
        ("coast-down", "coastdown_healthy", "coastdown_crack40", 37),
    ] {
        let base = d.join(format!("{healthy}.json"));
        let run = |sc: &Path, out: &str| {
            let out = d.join(out);
            ok(&bin()
                .args(scenario_run(&cfg, sc, &r, &out, &base))
                .output()
                .unwrap());
            (
                alerts(&out),
                records(&out, "/transient/disk2_x"),
                records(&out, "/windows"),
            )
        };
        let (a, t, w) = run(&scenario(healthy), &format!("{healthy}_learn"));
        let learned: Vec<_> = a.iter().filter(|a| a["kind"] == "learned").collect();
        assert_eq!(learned.len(), 2, "{a:?}");
        assert!(
            learned.iter().all(|a| a["message"]
                .as_str()
                .unwrap()
                .contains(&format!("transient baseline learned from the {dir}"))),
            "{learned:?}"
        );
        assert_eq!(t.len(), 1, "one transient record per channel");
        assert!(
            t[0]["bins"].as_array().unwrap().len() > 500 && t[0]["verdict"].is_null(),
            "{}",
            t[0]["bins"].as_array().unwrap().len()
        );
        let want = if dir == "run-up" {
            "run_up"
        } else {
            "coast_down"
        };
        assert!(
            w.iter().all(|w| w["state"] == want),
            "every window is in the {dir}: {w:?}"
        );
        // The researcher's path: the Bode data as CSV, one row per speed bin.
        let csv = d.join(format!("{healthy}.csv"));
        ok(&bin()
            .args([
                "export",
                d.join(format!("{healthy}_learn")).to_str().unwrap(),
                "--topic",
                "/transient/disk2_x",
                "--csv",
                csv.to_str().unwrap(),
            ])
            .output()
            .unwrap());
        let text = std::fs::read_to_string(&csv).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        assert!(
            [
                "bin.rpm",
                "bin.v1.re",
                "bin.v2.re",
                "bin.v2.im",
                "bin.sd_2x",
                "direction"
            ]
            .iter()
            .all(|c| header.contains(c)),
            "{header:?}"
        );
        assert_eq!(
            text.lines().count() - 1,
            t[0]["bins"].as_array().unwrap().len(),
            "a row per bin"
        );
        // Another seed of the healthy rotor: judged, no departure.
        let other = d.join(format!("{healthy}_seed{seed}.toml"));
        std::fs::write(
            &other,
            std::fs::read_to_string(scenario(healthy))
                .unwrap()
                .replace("seed = ", &format!("seed = {seed}\n# was: seed = ")),
        )
        .unwrap();
        let (a, t, _) = run(&other, &format!("{healthy}_other"));
        assert!(
            a.iter()
                .all(|a| a["kind"] != "transient" && a["kind"] != "raised"),
            "{a:?}"
        );
        assert!(
            t[0]["verdict"]["departs_rpm"].is_null()
                && t[0]["verdict"]["compared"].as_u64().unwrap() > 500,
            "{}",
            t[0]["verdict"]
        );
        // The cracked rotor departs; the alert names the 2X near half the first critical.
        let (a, t, _) = run(&scenario(cracked), &format!("{cracked}_judge"));
        let tr: Vec<_> = a.iter().filter(|a| a["kind"] == "transient").collect();
        assert_eq!(tr.len(), 2, "both channels: {a:?}");
        for x in &tr {
            let rpm = x["rpm"].as_f64().unwrap();
            assert!(
                (rpm / (0.5 * critical) - 1.0).abs() < 0.06,
                "{dir}: named {rpm} rpm, half critical {:.0}: {x}",
                0.5 * critical
            );
            assert!(
                x["message"]
                    .as_str()
                    .unwrap()
                    .contains("near half the first critical")
                    && x["level"] != "normal",
                "{x}"
            );
            assert!(
                x["amp_2x"].as_f64().unwrap() > 1.5 * x["baseline_2x"].as_f64().unwrap(),
                "{x}"
            );
        }
        let v = &t[0]["verdict"];
        let c = v["critical_rpm"].as_f64().unwrap();
        assert!(
            (c / critical - 1.0).abs() < 0.03,
            "{dir}: the baseline's 1X peak {c} rpm against the modal critical {critical} rpm"
        );
        assert!(
            a.iter().all(|a| a["kind"] != "raised"),
            "no steady band judged in a transient: {a:?}"
        );
        // The verdict carries every compared bin (what the Bode plot draws against the baseline).
        let bins = v["bins"].as_array().unwrap();
        assert_eq!(bins.len() as u64, v["compared"].as_u64().unwrap());
        assert!(
            bins.windows(2)
                .all(|b| b[1]["rpm"].as_f64() > b[0]["rpm"].as_f64())
                && bins.iter().all(|b| b["tolerance"].as_f64().unwrap() > 0.0),
            "ascending, each with its tolerance"
        );
        // `plot` draws the Bode figures of one channel, and says so when a figure has no data.
        let figs = d.join(format!("{cracked}_plot"));
        let out = ok_stdout(
            &bin()
                .args([
                    "plot",
                    d.join(format!("{cracked}_judge")).to_str().unwrap(),
                    "--figure",
                    "bode",
                    "--channel",
                    "disk2_x",
                    "-o",
                    figs.to_str().unwrap(),
                ])
                .output()
                .unwrap(),
        );
        for f in [
            "bode_disk2_x.png",
            "bode_1x_disk2_x.png",
            "bode_phase_disk2_x.png",
            "polar_disk2_x.png",
        ] {
            assert!(
                out.contains(f) && std::fs::metadata(figs.join(f)).unwrap().len() > 10_000,
                "{f}: {out}"
            );
        }
        assert!(
            !figs.join("bode_disk2_y.png").exists(),
            "only the channel asked for"
        );
        let o = bin()
            .args([
                "plot",
                d.join(format!("{cracked}_judge")).to_str().unwrap(),
                "--figure",
                "envelope",
                "-o",
                figs.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(
            !o.status.success()
                && String::from_utf8_lossy(&o.stderr).contains("no envelope figure"),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        if dir == "run-up" {
            // Without a keyphasor (`source.keyphasor = false`: revolutions from the speed channel,
            // phases against the 1X) into the same baseline file: learned as its own baseline,
            // the healthy repeat passes and the crack departs near half critical the same way.
            let nokp = light_config_as(
                &d,
                "nokp.toml",
                "",
                "[source]\nkeyphasor = false\n[display]\namplitude = \"pk-pk\"\n",
            );
            let run = |sc: &Path, out: &str| {
                let out = d.join(out);
                ok(&bin()
                    .args(scenario_run(&nokp, sc, &r, &out, &base))
                    .output()
                    .unwrap());
                (alerts(&out), records(&out, "/transient/disk2_x"))
            };
            let (a, t) = run(&scenario(healthy), "nokp_learn");
            assert!(
                a.len() == 2
                    && a.iter().all(|a| a["kind"] == "learned"
                        && a["message"]
                            .as_str()
                            .unwrap()
                            .contains("phases against the 1X")),
                "{a:?}"
            );
            // Printed pk-pk (display.amplitude), recorded 0-pk: the message's 2X peak is twice
            // the largest |v2| of the record, which says it is 0-pk.
            let peak = t[0]["bins"]
                .as_array()
                .unwrap()
                .iter()
                .map(|b| {
                    b["v2"][0]
                        .as_f64()
                        .unwrap()
                        .hypot(b["v2"][1].as_f64().unwrap())
                })
                .fold(0.0, f64::max);
            let m = a[0]["message"].as_str().unwrap();
            let printed: f64 = m
                .split("2X peak ")
                .nth(1)
                .and_then(|s| s.split(" um pk-pk at ").next())
                .and_then(|v| v.parse().ok())
                .expect(m);
            assert!(
                (printed / (2e6 * peak) - 1.0).abs() < 1e-3
                    && t[0]["convention"].as_str().unwrap().contains("0-pk"),
                "{m}: {printed} against 2 x {peak}"
            );
            assert_eq!(t[0]["reference"], "1x");
            assert!(
                t[0]["bins"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|b| b["v1"][1].as_f64().unwrap().abs()
                        < 1e-15 * b["v1"][0].as_f64().unwrap().abs().max(1e-300) + 1e-18),
                "1X on the real axis"
            );
            let page = d.join("nokp_page");
            ok(&bin()
                .args([
                    "report",
                    d.join("nokp_learn").to_str().unwrap(),
                    "--out",
                    page.to_str().unwrap(),
                ])
                .output()
                .unwrap());
            assert!(std::fs::read_to_string(page.join("index.html"))
                .unwrap()
                .contains("Amplitudes pk-pk (twice the 0-pk of each order)"));
            let (a, t) = run(&other, "nokp_other");
            assert!(a.iter().all(|a| a["kind"] != "transient"), "{a:?}");
            assert!(
                t[0]["verdict"]["departs_rpm"].is_null()
                    && t[0]["verdict"]["compared"].as_u64().unwrap() > 500,
                "{}",
                t[0]["verdict"]
            );
            let (a, _) = run(&scenario(cracked), "nokp_crack");
            let tr: Vec<_> = a.iter().filter(|a| a["kind"] == "transient").collect();
            assert_eq!(tr.len(), 2, "both channels: {a:?}");
            for x in &tr {
                let rpm = x["rpm"].as_f64().unwrap();
                assert!(
                    (rpm / (0.5 * critical) - 1.0).abs() < 0.06,
                    "no keyphasor: named {rpm} rpm, half critical {:.0}: {x}",
                    0.5 * critical
                );
                assert!(
                    x["evidence"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|e| e.as_str().unwrap().starts_with("phases against the 1X")),
                    "{x}"
                );
            }
            let b: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
            assert!(
                b["transients"]["disk2_x"]["run_up"]["reference"] == "keyphasor"
                    && b["transients_1x"]["disk2_x"]["run_up"]["reference"] == "1x",
                "each kind its own baseline"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Issue 19: a rig held at 2000 +- 3 rpm for 10 minutes (healthy) learns one band per channel,
/// centred on its speed, not two half-learned ones either side of 2000 rpm, and raises nothing.
#[test]
fn speed_jitter_across_a_band_edge_learns_one_band_and_raises_nothing() {
    let d = dir("jitter");
    let cfg = light_config(&d, "");
    // Speed every 5 s, +-3 rpm around 2000 (a fixed pseudo-random sequence; at most 1.2 rpm/s).
    let mut state = 12345u64;
    let points: Vec<String> = (0..=120)
        .map(|k| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            format!("[{}.0, {:.2}]", 5 * k, 2000.0 + 6.0 * (u - 0.5))
        })
        .collect();
    let sc = d.join("jitter.toml");
    std::fs::write(&sc, format!("name = \"jitter\"\nseed = 41\nduration_s = 600.0\n[speed]\npoints = [{}]\n[crack]\ndepth_ratio = 0.0\n[interference]\nenabled = true\n", points.join(", "))).unwrap();
    let out = d.join("run");
    let base = d.join("b.json");
    ok(&bin()
        .args(scenario_run(&cfg, &sc, &rig("jit"), &out, &base))
        .output()
        .unwrap());
    let a = alerts(&out);
    let kinds = |k: &str| a.iter().filter(|a| a["kind"] == k).count();
    assert_eq!(
        (
            kinds("learning"),
            kinds("learned"),
            kinds("raised"),
            kinds("transient")
        ),
        (2, 2, 0, 0),
        "{a:?}"
    );
    let w = records(&out, "/windows");
    assert!(
        w.len() >= 149 && w.iter().all(|w| w["state"] == "steady"),
        "{} windows",
        w.len()
    );
    let speeds: Vec<f64> = w.iter().map(|w| w["speed_rpm"].as_f64().unwrap()).collect();
    assert!(
        speeds.iter().any(|&s| s < 2000.0) && speeds.iter().any(|&s| s > 2000.0),
        "the speed crosses 2000 rpm: {speeds:?}"
    );
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
    for ch in ["disk2_x", "disk2_y"] {
        let bands = b["channels"][ch].as_object().unwrap();
        assert_eq!(bands.len(), 1, "{ch}: {bands:?}");
        let centre: f64 = bands.keys().next().unwrap().parse().unwrap();
        assert!(
            (centre - 2000.0).abs() <= 3.0,
            "{ch}: band centred at {centre}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Waits until `path` contains `needle` (a daemon's log), or panics after `secs`.
fn wait_for_text(path: &Path, needle: &str, secs: f64) -> String {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        assert!(
            t0.elapsed().as_secs_f64() < secs,
            "no {needle:?} within {secs} s in {}:\n{text}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The live source end to end: `rotorwatch feed` in another process gives the alerts of
/// `run --replay` of the same recording; a feeder that stops turns the channels not-OK within
/// the timeout, a restarted one resumes analysis, and a feeder at another rate is rejected.
#[test]
fn live_frames_from_a_feeder_give_the_replay_alerts_and_survive_feeder_faults() {
    let d = dir("live");
    let cfg = light_config(&d, "");
    let live_cfg = light_config_as(
        &d,
        "live.toml",
        "",
        "[source]\nkind = \"live\"\nlive_timeout_s = 1.5\n",
    );
    let (sc, rec) = simulated(&d, 60.0, 36.0);
    run_replay(
        &cfg,
        &rec,
        &rig("lrep"),
        &d.join("replayed"),
        &d.join("rep.json"),
    );
    let replayed = alerts(&d.join("replayed"));
    assert!(
        replayed.iter().any(|a| a["kind"] == "raised"),
        "{replayed:?}"
    );

    let r = rig("lvfeed");
    let (mut daemon, log) = live_daemon(&live_cfg, &r, &d);
    // A second daemon for the running rig is refused, naming the pid, and creates nothing.
    let second = common::output_within(
        bin().args([
            "run",
            "--config",
            live_cfg.to_str().unwrap(),
            "--rig",
            &r,
            "--out",
            d.join("second").to_str().unwrap(),
            "--baseline",
            d.join("b2.json").to_str().unwrap(),
        ]),
        20.0,
    );
    let msg = String::from_utf8_lossy(&second.stderr);
    assert!(
        !second.status.success()
            && msg.contains(&format!(
                "rig '{r}' is already running (pid {}",
                daemon.id()
            )),
        "{msg}"
    );
    assert!(!d.join("second").exists(), "no half-made run directory");
    // A consumer without a daemon says what it waits for.
    let lonely = bin()
        .args(["alerts", "--rig", "nobodyhere", "--wait-s", "0.3"])
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&lonely.stderr);
    assert!(
        !lonely.status.success() && msg.contains("waiting for rotorwatch/nobodyhere/alert"),
        "{msg}"
    );
    let mut consumer = bin()
        .args(["alerts", "--rig", &r])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = collect_lines(&mut consumer);
    let feed = |src: &[&str]| {
        let mut args = vec!["feed", "--rig", &r, "--speedup", "5", "--wait-s", "30"];
        args.extend_from_slice(src);
        ok(&bin().args(&args).output().unwrap())
    };
    feed(&[rec.to_str().unwrap()]);
    // The same rig, --out and baseline: the rig lock refuses it before it opens anything, and
    // another rig aimed at the running daemon's directory (or inside it) is refused too; the
    // running daemon's files are untouched.
    let before = dir_bytes(&d.join("run"));
    let same = common::output_within(
        bin().args([
            "run",
            "--config",
            live_cfg.to_str().unwrap(),
            "--rig",
            &r,
            "--out",
            d.join("run").to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ]),
        20.0,
    );
    let msg = String::from_utf8_lossy(&same.stderr);
    assert!(
        !same.status.success()
            && msg.contains(&format!(
                "rig '{r}' is already running (pid {}, lock",
                daemon.id()
            )),
        "{msg}"
    );
    for out in [d.join("run"), d.join("run/inner")] {
        let other = common::output_within(
            bin().args([
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--pace",
                "max",
                "--rig",
                &rig("lvother"),
                "--out",
                out.to_str().unwrap(),
                "--baseline",
                d.join("b3.json").to_str().unwrap(),
            ]),
            60.0,
        );
        let msg = String::from_utf8_lossy(&other.stderr);
        assert!(
            !other.status.success()
                && msg.contains(&format!("of a running rotorwatch (pid {})", daemon.id())),
            "{msg}"
        );
    }
    assert!(!d.join("run/inner").exists());
    assert!(dir_bytes(&d.join("run")) >= before, "never truncated");
    // The publisher is gone: within live_timeout_s every channel is not OK, and the daemon waits.
    let text = wait_for_text(&log, "every channel is not OK", 20.0);
    assert!(
        daemon.try_wait().unwrap().is_none(),
        "the daemon keeps waiting: {text}"
    );
    // A consumer that joins now, after the last alert, gets the history on connect: every
    // alert so far (the run's alerts.jsonl), the latched level of each channel with it.
    std::thread::sleep(Duration::from_millis(500));
    let so_far: Vec<serde_json::Value> = std::fs::read_to_string(d.join("run/alerts.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let late = common::output_within(
        bin().args(["alerts", "--rig", &r, "--count", &so_far.len().to_string()]),
        15.0,
    );
    let got: Vec<serde_json::Value> = String::from_utf8_lossy(&late.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        got.iter().map(alert_key).collect::<Vec<_>>(),
        so_far.iter().map(alert_key).collect::<Vec<_>>(),
        "late joiner: {}",
        String::from_utf8_lossy(&late.stderr)
    );
    let latched = |v: &[serde_json::Value]| {
        v.iter()
            .rev()
            .find(|a| a["channel"] == "x+y" || a["channel"] == "disk2_x")
            .map(|a| a["level"].clone())
    };
    let top = replayed
        .iter()
        .filter(|a| a["kind"] == "raised")
        .map(|a| a["level"].as_str().unwrap().to_string())
        .max_by_key(|l| ["alert", "danger"].iter().position(|x| x == l))
        .unwrap();
    assert_eq!(
        latched(&got),
        Some(serde_json::Value::from(top.clone())),
        "the late joiner sees the latched {top}"
    );
    // A restarted publisher (sequence from 0 again) is picked up and analysed; killed with -9
    // mid-run, its silence turns the channels not-OK again within the timeout.
    let mut feeder = bin()
        .args([
            "feed",
            "--rig",
            &r,
            "--wait-s",
            "30",
            "--scenario",
            sc.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_text(&log, "the frame publisher restarted", 20.0);
    wait_for_text(&log, "frames on", 20.0);
    std::thread::sleep(Duration::from_secs(9));
    kill9(&mut feeder);
    let t_kill = Instant::now();
    let before = std::fs::read_to_string(&log)
        .unwrap()
        .matches("every channel is not OK")
        .count();
    loop {
        let now = std::fs::read_to_string(&log)
            .unwrap()
            .matches("every channel is not OK")
            .count();
        if now > before {
            break;
        }
        assert!(
            t_kill.elapsed().as_secs_f64() < 1.5 + 1.0,
            "not-OK within live_timeout_s of the kill"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!(
        "not-OK {:.2} s after the feeder was killed (live_timeout_s = 1.5)",
        t_kill.elapsed().as_secs_f64()
    );
    // A publisher at another rate is rejected with both rates named.
    let other = d.join("other_rate.toml");
    std::fs::write(
        &other,
        "name = \"other\"\nseed = 6\nduration_s = 2.0\nrate_hz = 4096.0\n[speed]\nrpm = 2000.0\n",
    )
    .unwrap();
    feed(&["--scenario", other.to_str().unwrap()]);
    let text = wait_for_text(&log, "4096 Hz", 20.0);
    assert!(
        text.contains("rate changed from 8192 Hz to 4096 Hz"),
        "{text}"
    );
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    let status = daemon.wait().unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "{status:?}\n{text}");
    assert!(
        !text.contains('\x1b'),
        "no colour codes in a log that is not a terminal"
    );
    std::thread::sleep(Duration::from_millis(500));
    kill9(&mut consumer);

    let all = alerts(&d.join("run"));
    // Up to the first silence, the alerts are the replay's: kind, level, channel, window, 2X.
    let silence = all
        .iter()
        .position(|a| a["kind"] == "not_ok")
        .expect("not-OK after the feeder stopped");
    let (l, rp): (Vec<_>, Vec<_>) = (
        all[..silence].iter().map(alert_key).collect(),
        replayed.iter().map(alert_key).collect(),
    );
    assert_eq!(l, rp);
    let not_ok: Vec<&str> = all[silence..]
        .iter()
        .take_while(|a| a["kind"] == "not_ok")
        .map(|a| a["channel"].as_str().unwrap())
        .collect();
    assert_eq!(not_ok, vec!["disk2_x", "disk2_y"], "{all:?}");
    assert!(
        all[silence]["message"]
            .as_str()
            .unwrap()
            .contains("no frame"),
        "{}",
        all[silence]
    );
    // The restarted feeder's windows turned both channels OK again.
    let oks: Vec<&str> = all[silence..]
        .iter()
        .filter(|a| a["kind"] == "ok")
        .map(|a| a["channel"].as_str().unwrap())
        .collect();
    assert_eq!(oks, vec!["disk2_x", "disk2_y"], "{all:?}");
    let windows = records(&d.join("run"), "/windows");
    assert!(
        windows.iter().filter(|w| w["status"] == "done").count() >= 15 + 2,
        "{} windows",
        windows.len()
    );
    let events: Vec<String> = records(&d.join("run"), "/source")
        .iter()
        .map(|e| e["event"].as_str().unwrap().to_string())
        .collect();
    for e in ["silent", "resumed", "restarted", "rejected"] {
        assert!(events.iter().any(|x| x == e), "{e} in {events:?}");
    }
    assert_schemas_validate(&d.join("run"));
    // The consumer in another process got every alert as they happened.
    let got: Vec<serde_json::Value> = lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        got.iter()
            .map(|a| (a["sequence"].as_u64(), a["kind"].clone()))
            .collect::<Vec<_>>(),
        all.iter()
            .map(|a| (a["sequence"].as_u64(), a["kind"].clone()))
            .collect::<Vec<_>>()
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Every JSON message of a results file validates against its own channel's JSON Schema, by the
/// jsonschema PyPI package (the reference validator) reading with the Python mcap library.
fn assert_schemas_validate(run: &Path) {
    let Some(py) = common::peer_python_or_skip("results.mcap schema validation") else {
        return;
    };
    let results = &run_files(run, FileKind::Results)[0];
    let o = Command::new(py)
        .arg(common::root().join("tests/peers/schema_check.py"))
        .arg(results)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{}: messages fail their schema: {report}\n{}",
        results.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&report).unwrap();
    for topic in [
        "/alerts",
        "/alerts/log",
        "/windows",
        "/counters",
        "/tracker/disk2_x",
        "/orders/disk2_x",
    ] {
        assert!(
            v["checked"][topic].as_u64().unwrap_or(0) > 0,
            "{topic} checked: {report}"
        );
    }
    eprintln!("schemas: {report}");
}

/// examples/daq_publisher.py (iceoryx2 from PyPI) publishing a CSV feeds the daemon like the
/// recording it came from: the same windows, 1X and 2X amplitudes to 7 digits.
#[test]
fn python_daq_publisher_feeds_a_csv_as_the_recording_replays() {
    let Some(py) = common::peer_python_or_skip("python DAQ publisher") else {
        return;
    };
    let d = dir("pydaq");
    let cfg = light_config(&d, "");
    let live_cfg = light_config_as(
        &d,
        "live.toml",
        "",
        "[source]\nkind = \"live\"\nlive_timeout_s = 1.0\n",
    );
    let (_, rec) = simulated(&d, 40.0, 1000.0);
    run_replay(
        &cfg,
        &rec,
        &rig("pyrep"),
        &d.join("replayed"),
        &d.join("rep.json"),
    );
    // The two displacement channels as one CSV with a header of channel names.
    let mut cols = Vec::new();
    for ch in ["disk2_x", "disk2_y"] {
        let p = d.join(format!("{ch}.csv"));
        ok(&bin()
            .args([
                "export",
                rec.to_str().unwrap(),
                "--channel",
                ch,
                "--csv",
                p.to_str().unwrap(),
            ])
            .output()
            .unwrap());
        cols.push(
            std::fs::read_to_string(&p)
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(1).unwrap().to_string())
                .collect::<Vec<_>>(),
        );
    }
    let csv = d.join("daq.csv");
    let mut text = String::from("disk2_x,disk2_y\n");
    for (x, y) in cols[0].iter().zip(&cols[1]) {
        text.push_str(&format!("{x},{y}\n"));
    }
    std::fs::write(&csv, text).unwrap();
    let r = rig("pydaq");
    let (mut daemon, log) = live_daemon(&live_cfg, &r, &d);
    let o = Command::new(py)
        .arg(common::root().join("examples/daq_publisher.py"))
        .arg(&csv)
        .args([
            "--rate",
            "8192",
            "--rig",
            &r,
            "--rpm",
            "2000",
            "--speedup",
            "5",
            "--wait-s",
            "30",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    wait_for_text(&log, "every channel is not OK", 30.0);
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    assert!(
        daemon.wait().unwrap().success(),
        "{}",
        std::fs::read_to_string(&log).unwrap()
    );
    for ch in ["disk2_x", "disk2_y"] {
        let key = |p: &Path| -> Vec<(String, String)> {
            records(p, &format!("/tracker/{ch}"))
                .iter()
                .filter(|t| t["ok"] == true)
                .map(|t| {
                    (
                        format!("{:.6e}", t["amp_1x"].as_f64().unwrap()),
                        format!("{:.6e}", t["amp_2x"].as_f64().unwrap()),
                    )
                })
                .collect()
        };
        let (live, replayed) = (key(&d.join("run")), key(&d.join("replayed")));
        assert_eq!(live.len(), 10, "{ch}: 40 s of 4 s windows");
        assert_eq!(live, replayed, "{ch}");
    }
    let learned = alerts(&d.join("run"))
        .iter()
        .filter(|a| a["kind"] == "learned")
        .count();
    assert_eq!(learned, 2);
    let _ = std::fs::remove_dir_all(&d);
}

/// `study detection` judges its windows with `pipeline::track::judge_sequence`, the daemon's
/// tracking step; fed the observations a daemon run recorded (`/tracker/<ch>` holds the vectors
/// exactly), it gives the daemon's alerts, x/y voting included.
#[test]
fn the_study_tracking_path_gives_the_daemon_alerts_for_the_same_observations() {
    use rotorwatch::monitor::{Baseline, Observation, Tracker, Vector};
    use rotorwatch::pipeline::analyzer::ChannelResult;
    use rotorwatch::pipeline::track::{judge_sequence, WindowInfo};
    let d = dir("equiv");
    let cfg = light_config(&d, "[tracker]\nxy_vote = true\n");
    let (_, rec) = simulated(&d, 60.0, 36.0);
    let r = rig("equiv");
    run_replay(&cfg, &rec, &r, &d.join("run"), &d.join("b.json"));
    let results = d.join("run");
    let daemon = alerts(&results);
    assert!(
        daemon
            .iter()
            .any(|a| a["kind"] == "raised" && a["voted"] == true),
        "a voted raise: {daemon:?}"
    );
    let names = ["disk2_x", "disk2_y"];
    let tracks: Vec<Vec<serde_json::Value>> = names
        .iter()
        .map(|c| records(&results, &format!("/tracker/{c}")))
        .collect();
    let bearings: Vec<Vec<serde_json::Value>> = names
        .iter()
        .map(|c| records(&results, &format!("/bearing/{c}")))
        .collect();
    assert!(
        bearings
            .iter()
            .zip(&tracks)
            .all(|(b, t)| b.len() == t.len()),
        "a bearing record per judged window"
    );
    let windows: Vec<serde_json::Value> = records(&results, "/windows")
        .into_iter()
        .filter(|w| w["status"] == "done")
        .collect();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let seq: Vec<(WindowInfo, Vec<ChannelResult>)> = windows
        .iter()
        .enumerate()
        .map(|(k, w)| {
            let info = WindowInfo {
                seq: w["seq"].as_u64().unwrap(),
                start_s: f(&w["start_s"]),
                end_s: f(&w["end_s"]),
                end_ns: 0,
                speed_rpm: f(&w["speed_rpm"]),
                slope_rpm_per_s: None,
            };
            let results = names
                .iter()
                .zip(tracks.iter().zip(&bearings))
                .map(|(name, (t, b))| {
                    let t = &t[k];
                    let vec = |v: &serde_json::Value| Vector::new(f(&v[0]), f(&v[1]));
                    let obs = Observation {
                        window_seq: info.seq,
                        start_s: info.start_s,
                        end_s: info.end_s,
                        rpm: f(&t["rpm"]),
                        v1: vec(&t["v1"]),
                        v2: vec(&t["v2"]),
                        v3: vec(&t["v3"]),
                        fft_2x: f(&t["fft_2x"]),
                        coherence_2x: f(&t["coherence_2x"]),
                        line_db_2x: f(&t["line_db_2x"]),
                        bearing: Some(serde_json::from_value(b[k].clone()).unwrap()),
                        imfs: t["imfs"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|i| i.as_u64().unwrap() as usize - 1)
                            .collect(),
                        // The tracker reads a fault's message only.
                        quality: t["quality"].as_str().map_or(Ok(()), |q| {
                            Err(rotorwatch::monitor::QualityFault::Analysis(q.to_string()))
                        }),
                    };
                    ChannelResult::of(name, obs)
                })
                .collect();
            (info, results)
        })
        .collect();
    let c = rotorwatch::config::DaemonConfig::load(&cfg).unwrap();
    let study = judge_sequence(
        Tracker::new(c.tracker.clone(), Baseline::new(c.tracker.band_rpm))
            .with_bearing(c.bearing.clone()),
        &r,
        names.iter().map(|s| s.to_string()).collect(),
        seq,
    );
    let key = |a: &serde_json::Value| {
        (
            a["sequence"].as_u64(),
            a["kind"].to_string(),
            a["level"].to_string(),
            a["channel"].to_string(),
            a["voted"].as_bool(),
            a["window_seq"].as_u64(),
            a["message"].to_string(),
        )
    };
    let study: Vec<_> = study.iter().map(|a| key(&a.to_json())).collect();
    assert_eq!(study, daemon.iter().map(key).collect::<Vec<_>>());
    let _ = std::fs::remove_dir_all(&d);
}

/// A bit flipped in a recording: `inspect` exits 1 naming the damage, and `run --replay`
/// records the skipped chunk on `/source` naming the file, makes no window across the hole
/// (the windower's gap notice marks it), analyses the windows on both sides, and finishes its
/// files.
#[test]
fn a_damaged_recording_replays_around_the_damage_and_says_so() {
    let d = dir("flip");
    let cfg = light_config(&d, "");
    let (_, rec) = simulated(&d, 40.0, 1000.0);
    let mut bytes = std::fs::read(&rec).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x08;
    let bad = d.join("flipped.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let o = bin()
        .args(["inspect", bad.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The hole, as inspect sees it in the first channel (seconds from the file's start).
    let gap = &j["channels"][0]["gaps"][0];
    let (hole0, hole1) = (
        gap["at_s"].as_f64().unwrap(),
        gap["at_s"].as_f64().unwrap() + gap["length_s"].as_f64().unwrap(),
    );
    assert!(hole1 - hole0 > 1.0 && hole1 < 40.0, "{j}");
    run_replay(&cfg, &bad, &rig("flip"), &d.join("run"), &d.join("b.json"));
    let results = d.join("run");
    let ev = records(&results, "/source");
    assert!(
        ev.iter().any(|e| e["event"] == "damaged"
            && e["message"].as_str().unwrap().contains("flipped.mcap")
            && e["message"].as_str().unwrap().contains("CRC")),
        "{ev:?}"
    );
    assert!(
        ev.iter().any(|e| e["event"] == "gap"),
        "the window across the hole is marked: {ev:?}"
    );
    let done: Vec<(f64, f64)> = records(&results, "/windows")
        .iter()
        .filter(|w| w["status"] == "done")
        .map(|w| (w["start_s"].as_f64().unwrap(), w["end_s"].as_f64().unwrap()))
        .collect();
    assert!(
        done.iter()
            .all(|&(a, b)| b <= hole0 + 1e-6 || a >= hole1 - 1e-6),
        "no window spans the hole {hole0}..{hole1} s: {done:?}"
    );
    assert!(
        done.iter().any(|w| w.1 <= hole0) && done.iter().any(|w| w.0 >= hole1),
        "windows on both sides of the hole: {done:?}"
    );
    assert!(done.len() < 10, "{done:?}");
    // A replay whose output would be its own input is refused before any file is opened.
    let own = d.join("own");
    std::fs::create_dir_all(&own).unwrap();
    std::fs::copy(&rec, own.join("raw.mcap")).unwrap();
    let o = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--replay",
            own.join("raw.mcap").to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &rig("own"),
            "--out",
            own.to_str().unwrap(),
            "--baseline",
            d.join("b3.json").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.code() == Some(1) && err.contains("the run directory exists and is not empty"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(own.join("raw.mcap")).unwrap(),
        std::fs::read(&rec).unwrap(),
        "the recording is untouched"
    );
    // A rate that changes mid-file: replayed at its first rate up to the change, never mixed.
    let mixed = d.join("mixed.mcap");
    rewrite(&rec, &mixed, |b| {
        if b.first_sample_time_ns >= 20_000_000_000 {
            b.sample_rate_hz = 4096.0;
        }
    });
    run_replay(
        &cfg,
        &mixed,
        &rig("mixed"),
        &d.join("run2"),
        &d.join("b2.json"),
    );
    let results = d.join("run2");
    let ev = records(&results, "/source");
    assert!(
        ev.iter().any(|e| e["event"] == "damaged"
            && e["message"]
                .as_str()
                .unwrap()
                .contains("changes rate from 8192 Hz to 4096 Hz")),
        "{ev:?}"
    );
    let windows: Vec<_> = records(&results, "/windows")
        .into_iter()
        .filter(|w| w["status"] == "done")
        .collect();
    assert_eq!(windows.len(), 5, "20 s at 8192 Hz: {windows:?}");
    assert_eq!(windows[4]["end_s"].as_f64(), Some(20.0));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_small_dev_shm_is_a_clear_start_up_error_that_leaves_nothing() {
    // A private mount namespace with a 16 MB /dev/shm (the default rig needs about 30 MB).
    let probe = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            "mount -t tmpfs -o size=16m tmpfs /dev/shm",
        ])
        .output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!("SKIP a_small_dev_shm_is_a_clear_start_up_error_that_leaves_nothing: cannot make a private /dev/shm here (needs root and unshare -m)");
        return;
    }
    let d = dir("smallshm");
    let out = d.join("run");
    let cmd = format!(
        "mount -t tmpfs -o size=16m tmpfs /dev/shm && {} run --pace max --rig {} --out {} --baseline {}; rc=$?; echo \"left: $(ls -A /dev/shm | grep -v global_mgmt | wc -l)\"; exit $rc",
        env!("CARGO_BIN_EXE_rotorwatch"),
        rig("shm"),
        out.display(),
        d.join("b.json").display()
    );
    let o = Command::new("unshare")
        .args(["-m", "sh", "-c", &cmd])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/dev/shm has 16.8 MB free") && err.contains("needs about"),
        "{err}"
    );
    // iceoryx2's node-id counter (global_mgmt) outlives every process by design; nothing else.
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("left: 0"),
        "no segment left behind: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(!out.exists(), "no run directory");
    let _ = std::fs::remove_dir_all(&d);
}

/// Raw samples per channel in a run's raw files, with the first sample time of each block.
fn raw_blocks(run: &Path) -> BTreeMap<String, Vec<(u64, usize)>> {
    let mut out: BTreeMap<String, Vec<(u64, usize)>> = BTreeMap::new();
    for f in run_files(run, FileKind::Raw) {
        assert!(
            mcap::Summary::read(&std::fs::read(&f).unwrap())
                .unwrap()
                .is_some(),
            "{} finished",
            f.display()
        );
        for m in RawReader::open(&f).unwrap() {
            if let RawMessage::Block { topic, block } = m.unwrap() {
                out.entry(topic)
                    .or_default()
                    .push((block.first_sample_time_ns, block.samples.len()));
            }
        }
    }
    out
}

#[test]
fn twenty_minutes_rotate_into_readable_files_that_replay_to_the_same_alerts_and_on_alert_keeps_only_alert_data(
) {
    let d = dir("rotate");
    // 20 minutes of the twin, the crack from minute 10: raw files every 2 min, results every 5.
    let sc = short_scenario(&d, 1200.0, 600.0);
    let light8 = |name: &str, recording: &str| {
        let p = d.join(name);
        std::fs::write(&p, format!("[analysis]\nensemble = 8\nscalograms = false\n[workers]\ncount = 2\n[recording]\nmin_free_bytes = 0\n{recording}")).unwrap();
        p
    };
    let cfg = light8(
        "rot.toml",
        "raw_rotate_s = 120.0\nresults_rotate_s = 300.0\n",
    );
    let run = d.join("runs/live");
    let r = rig("rot");
    ok(&bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &r,
            "--out",
            run.to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .output()
        .unwrap());
    let raw = run_files(&run, FileKind::Raw);
    let results = run_files(&run, FileKind::Results);
    assert_eq!((raw.len(), results.len()), (10, 4), "{raw:?} {results:?}");
    // Named by their first data time (UTC), in order, each on its own a whole 2 minutes.
    let names: Vec<String> = raw
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted);
    let blocks = raw_blocks(&run);
    for (topic, b) in &blocks {
        assert_eq!(
            b.iter().map(|x| x.1).sum::<usize>(),
            1200 * 8192,
            "{topic}: every sample kept"
        );
        assert!(
            b.windows(2)
                .all(|w| w[1].0 == w[0].0 + (w[0].1 as u64 * 1_000_000_000 / 8192)),
            "{topic}: contiguous across files"
        );
    }
    let live = alerts(&run);
    assert!(live.iter().any(|a| a["kind"] == "raised"), "{live:?}");
    assert_eq!(
        live.len(),
        std::fs::read_to_string(run.join("alerts.jsonl"))
            .unwrap()
            .lines()
            .count(),
        "alerts.jsonl holds every alert"
    );
    // The run directory replays as one recording, to the same alerts; with raw = "on_alert"
    // the replay keeps only the data around its raised alerts.
    let oa = light8(
        "oa.toml",
        "raw = \"on_alert\"\npre_alert_s = 8.0\npost_alert_s = 12.0\n",
    );
    let rep = d.join("replays/rep");
    ok(&bin()
        .args([
            "run",
            "--config",
            oa.to_str().unwrap(),
            "--replay",
            run.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &rig("rotrep"),
            "--out",
            rep.to_str().unwrap(),
            "--baseline",
            d.join("b2.json").to_str().unwrap(),
        ])
        .output()
        .unwrap());
    let replayed = alerts(&rep);
    assert_eq!(
        live.iter().map(alert_key).collect::<Vec<_>>(),
        replayed.iter().map(alert_key).collect::<Vec<_>>()
    );
    // Kept: the frames starting inside [raised window start - 8 s, its end + 12 s] of each raise.
    let origin = blocks.values().next().unwrap()[0].0;
    let spans: Vec<(u64, u64)> = replayed
        .iter()
        .filter(|a| a["kind"] == "raised")
        .map(|a| {
            (
                origin + (a["start_s"].as_f64().unwrap() * 1e9) as u64 - 8_000_000_000,
                origin + (a["end_s"].as_f64().unwrap() * 1e9) as u64 + 12_000_000_000,
            )
        })
        .collect();
    let kept = raw_blocks(&rep);
    for (topic, all) in &blocks {
        let want: usize = all
            .iter()
            .filter(|(t, _)| spans.iter().any(|&(a, b)| *t >= a && *t <= b))
            .map(|x| x.1)
            .sum();
        let got: usize = kept[topic].iter().map(|x| x.1).sum();
        assert_eq!(
            got,
            want,
            "{topic}: samples kept around {} raised alert(s)",
            spans.len()
        );
        assert!(got > 0 && got < 1200 * 8192 / 10, "{topic}: {got} samples");
    }
    // A byte budget under the first run's parent: a new run deletes that run's oldest raw
    // files first (never results or alerts), and says so in its index.
    let one = std::fs::metadata(&raw[0]).unwrap().len();
    let tiny = short_scenario(&d, 8.0, 1000.0);
    let bcfg = light8("budget.toml", &format!("raw_max_bytes = {}\n", 7 * one));
    let third = d.join("runs/third");
    ok(&bin()
        .args([
            "run",
            "--config",
            bcfg.to_str().unwrap(),
            "--scenario",
            tiny.to_str().unwrap(),
            "--pace",
            "max",
            "--rig",
            &rig("rotb"),
            "--out",
            third.to_str().unwrap(),
            "--baseline",
            d.join("b3.json").to_str().unwrap(),
        ])
        .output()
        .unwrap());
    let gone: Vec<&PathBuf> = raw.iter().filter(|p| !p.exists()).collect();
    assert!(
        gone.len() >= 3 && gone.iter().zip(&raw).all(|(g, r)| *g == r),
        "the oldest go first: {gone:?}"
    );
    assert!(results.iter().all(|p| p.exists()) && run.join("alerts.jsonl").exists());
    let ix: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(third.join("index.json")).unwrap()).unwrap();
    assert_eq!(
        ix["deletions"].as_array().unwrap().len(),
        gone.len(),
        "{ix}"
    );
    assert!(
        ix["deletions"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("recording.raw_max_bytes"),
        "{ix}"
    );
    // The first run still replays from what is left, and inspect reads its directory.
    assert!(run_files(&run, FileKind::Raw).len() == raw.len() - gone.len());
    let _ = std::fs::remove_dir_all(&d);
}

/// A tmpfs of `size` mounted at `at` (unmounted when dropped), or `None` where none can be made.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(at).ok()?;
        let o = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "tmpfs",
                at.to_str()?,
            ])
            .output()
            .ok()?;
        o.status.success().then(|| Tmpfs(at.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Issue 45 item 5: the run directory removed mid-run. What was written there is gone, so the
/// stream gets a `storage` not_ok alert (the log names the directory), the daemon goes on analysing (the baseline is
/// still saved), and it exits non-zero saying what was lost.
#[test]
fn a_run_directory_removed_mid_run_is_a_storage_alert_and_a_failed_exit() {
    let d = dir("rundirgone");
    let sc = short_scenario(&d, 24.0, 1000.0);
    let cfg = light_config(&d, "[tracker]\nlearn_windows = 3\n");
    let r = rig("gone");
    let mut consumer = bin()
        .args(["alerts", "--rig", &r])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = collect_lines(&mut consumer);
    let log = d.join("daemon.log");
    let run = d.join("run");
    let base = d.join("b.json");
    let mut daemon = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
            "--pace",
            "realtime",
            "--rig",
            &r,
            "--out",
            run.to_str().unwrap(),
            "--baseline",
            base.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    wait_for_text(&log, "Pipeline ready", 30.0);
    std::thread::sleep(Duration::from_secs(6));
    std::fs::remove_dir_all(&run).unwrap();
    let status = daemon.wait().unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(!status.success(), "exit {status:?}: {text}");
    assert!(
        text.contains("was removed or replaced during the run"),
        "{text}"
    );
    assert!(base.exists(), "the baseline is still saved: {text}");
    std::thread::sleep(Duration::from_millis(500));
    kill9(&mut consumer);
    let got: Vec<serde_json::Value> = lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(
        got.iter()
            .any(|a| a["channel"] == "storage" && a["kind"] == "not_ok"),
        "{got:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_full_disk_keeps_analysis_and_alerts_going_records_the_fault_and_resumes_when_space_returns() {
    let d = dir("diskfull");
    let Some(fs) = Tmpfs::mount(&d.join("small"), "8m") else {
        eprintln!("SKIP a_full_disk_...: cannot mount a tmpfs here (needs root)");
        return;
    };
    // About 1.5 MB left for the run: its raw files fill it within the first seconds of data.
    let filler = fs.0.join("filler");
    std::fs::write(&filler, vec![1u8; 6_900_000]).unwrap();
    let sc = short_scenario(&d, 40.0, 20.0);
    let cfg = light_config(
        &d,
        "[recording]\nmin_free_bytes = 0\nraw_rotate_s = 10.0\n[tracker]\nlearn_windows = 3\n",
    );
    let r = rig("full");
    let mut consumer = bin()
        .args(["alerts", "--rig", &r])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = collect_lines(&mut consumer);
    let log = d.join("daemon.log");
    let run = fs.0.join("run");
    let mut daemon = bin()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
            "--pace",
            "realtime",
            "--rig",
            &r,
            "--out",
            run.to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let text = wait_for_text(&log, "stopped:", 30.0);
    assert!(text.contains("No space left on device"), "{text}");
    // Space returns: writing resumes within the retry interval.
    std::fs::remove_file(&filler).unwrap();
    wait_for_text(&log, "resumed in", 15.0);
    let status = daemon.wait().unwrap();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "{text}");
    std::thread::sleep(Duration::from_millis(500));
    kill9(&mut consumer);
    let got: Vec<serde_json::Value> = lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // The stream carried the storage state and every alert of the run, raised ones included.
    let storage: Vec<&str> = got
        .iter()
        .filter(|a| a["channel"] == "storage")
        .map(|a| a["kind"].as_str().unwrap())
        .collect();
    assert!(
        storage.first() == Some(&"not_ok") && storage.last() == Some(&"ok"),
        "{storage:?}"
    );
    assert!(got.iter().any(|a| a["kind"] == "raised"), "{got:?}");
    let logged: Vec<serde_json::Value> = std::fs::read_to_string(run.join("alerts.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        got.iter().map(alert_key).collect::<Vec<_>>(),
        logged.iter().map(alert_key).collect::<Vec<_>>(),
        "alerts.jsonl caught up"
    );
    // Every file left reads back; the fault is in the results; the baseline was saved.
    let windows = records(&run, "/windows");
    assert_eq!(
        windows.iter().filter(|w| w["status"] == "done").count(),
        10,
        "every window analysed"
    );
    let ev = records(&run, "/storage");
    assert!(
        ev.iter().any(|e| e["event"] == "fault") && ev.iter().any(|e| e["event"] == "resumed"),
        "{ev:?}"
    );
    let ix: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("index.json")).unwrap()).unwrap();
    for f in ix["files"].as_array().unwrap() {
        let p = run.join(f["name"].as_str().unwrap());
        if f["kind"] == "raw" {
            assert!(
                RawReader::open(&p).unwrap().filter_map(|m| m.ok()).count() > 0
                    || f["state"] == "unfinished",
                "{f}"
            );
        }
    }
    assert!(
        ix["files"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["state"] == "unfinished"),
        "the file the disk cut is marked: {ix}"
    );
    assert!(d.join("b.json").exists(), "baseline saved on its own disk");
    drop(fs);
    let _ = std::fs::remove_dir_all(&d);
}

/// `sh -c script` as user nobody (setpriv), or `None` where privileges cannot be dropped.
fn as_nobody(script: &str) -> Option<Output> {
    let o = Command::new("setpriv")
        .args([
            "--reuid=nobody",
            "--regid=nogroup",
            "--clear-groups",
            "sh",
            "-c",
            script,
        ])
        .env("ROTORWATCH_LOG", "info")
        .output()
        .ok()?;
    Some(o)
}

#[test]
fn another_local_user_can_neither_consume_nor_write_segments_nor_stop_the_service_from_starting() {
    if as_nobody("true").is_none_or(|o| !o.status.success()) {
        eprintln!("SKIP another_local_user_...: cannot drop privileges to nobody here (needs root and setpriv)");
        return;
    }
    let d = dir("nobody");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
    let bin_path = env!("CARGO_BIN_EXE_rotorwatch");
    // Before the service starts, the other user plants what it can: iceoryx2's default root and
    // a global management segment under the shipped prefix, both with garbage.
    let planted = as_nobody("mkdir -p /tmp/iceoryx2 2>/dev/null; printf 'xxxxxxxxxxxxxxxx' > /dev/shm/rwtest_planted_node.0_10_0.global_mgmt; true").unwrap();
    assert!(planted.status.success());
    let base = d.join("iceoryx2.toml");
    std::fs::write(
        &base,
        format!(
            "[global]\nroot-path = \"{}/rt/iceoryx2/\"\nprefix = \"rwtest_\"\n",
            d.display()
        ),
    )
    .unwrap();
    let runtime = d.join("rt/iceoryx2.toml");
    let cfg = light_config(&d, &format!("[daemon]\nipc_config = \"{}\"\nipc_runtime_config = \"{}\"\n[source]\nkind = \"live\"\n", base.display(), runtime.display()));
    let r = rig("nob");
    let (mut daemon, log) = live_daemon(&cfg, &r, &d);
    // The daemon's runtime config and iceoryx2 root are its own (0640 / 0750).
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(
        (
            mode(&runtime),
            mode(&d.join("rt")),
            mode(&d.join("rt/iceoryx2"))
        ),
        (0o640, 0o750, 0o750)
    );
    let text = std::fs::read_to_string(&runtime).unwrap();
    let prefix = text
        .lines()
        .find_map(|l| l.strip_prefix("prefix = \""))
        .map(|p| p.trim_end_matches('"').to_string())
        .unwrap();
    assert!(
        prefix.starts_with("rwtest_") && prefix.len() == "rwtest_".len() + 17,
        "{prefix}"
    );
    // An acquisition process of the service's user, with the runtime config, feeds it (the
    // daemon's window and alert services exist from its first frame); a consumer connects.
    let tiny = short_scenario(&d, 8.0, 1000.0);
    ok(&bin()
        .env("ROTORWATCH_IPC_CONFIG", &runtime)
        .args([
            "feed",
            "--rig",
            &r,
            "--speedup",
            "4",
            "--wait-s",
            "20",
            "--scenario",
            tiny.to_str().unwrap(),
        ])
        .output()
        .unwrap());
    wait_for_text(&log, "Pipeline ready", 20.0);
    let mine = common::output_within(
        bin()
            .env("ROTORWATCH_IPC_CONFIG", &runtime)
            .args(["alerts", "--rig", &r, "--count", "1000"]),
        3.0,
    );
    assert!(
        String::from_utf8_lossy(&mine.stderr).contains("listening on"),
        "{}",
        String::from_utf8_lossy(&mine.stderr)
    );
    // The other user: no consumer with either config, no write into any of its segments.
    for config in [&runtime, &base] {
        let o = as_nobody(&format!(
            "ROTORWATCH_IPC_CONFIG={} timeout 10 {bin_path} alerts --rig {r} --count 1 --wait-s 2",
            config.display()
        ))
        .unwrap();
        assert!(
            !o.status.success() && !String::from_utf8_lossy(&o.stderr).contains("listening on"),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let segments: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&prefix)
        })
        .collect();
    assert!(
        !segments.is_empty(),
        "the service's segments carry its private prefix"
    );
    for s in &segments {
        assert_eq!(
            mode(s) & 0o077,
            0,
            "{} is the service's only: {:o}",
            s.display(),
            mode(s)
        );
        let o = as_nobody(&format!("printf 'xxxxxxxxxxxxxxxx' >> {}", s.display())).unwrap();
        assert!(
            !o.status.success(),
            "{} writable by another user",
            s.display()
        );
    }
    let _ = Command::new("kill")
        .args(["-TERM", &daemon.id().to_string()])
        .status();
    assert!(
        daemon.wait().unwrap().success(),
        "{}",
        std::fs::read_to_string(&log).unwrap()
    );
    let _ = std::fs::remove_file("/dev/shm/rwtest_planted_node.0_10_0.global_mgmt");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn kill9_during_baseline_saves_never_leaves_an_unloadable_baseline_and_a_failed_save_is_not_fatal()
{
    let d = dir("k9saves");
    // Saves every 0.1 s: a kill -9 at any moment lands in or between saves.
    let cfg = light_config(
        &d,
        "[daemon]\nbaseline_save_interval_s = 0.1\n[tracker]\nlearn_windows = 3\n",
    );
    let sc = short_scenario(&d, 60.0, 1000.0);
    let r = rig("k9s");
    let base = d.join("bases/b.json");
    let args = |out: &str| scenario_run(&cfg, &sc, &r, &d.join(out), &base);
    let mut rng = common::Rng(7);
    for k in 0..6 {
        let mut child = bin()
            .args(args(&format!("k{k}")))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(1500 + rng.below(3000) as u64));
        kill9(&mut child);
        if base.exists() {
            let text = std::fs::read_to_string(&base).unwrap();
            rotorwatch::monitor::Baseline::from_json(&text, "b.json", 50.0)
                .unwrap_or_else(|e| panic!("kill {k}: unloadable baseline: {e}\n{text}"));
        }
    }
    // A baseline directory that goes away under the run: every save fails, is logged and
    // retried, and the run goes on to its end; the final save lands once it is back.
    let log = d.join("fail.log");
    let mut child = bin()
        .args(args("fail"))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    wait_for_text(&log, "Pipeline ready", 30.0);
    std::fs::rename(d.join("bases"), d.join("bases.away")).unwrap();
    std::fs::write(d.join("bases"), b"not a directory").unwrap();
    wait_for_text(&log, "Baseline not saved; retrying", 20.0);
    std::fs::remove_file(d.join("bases")).unwrap();
    std::fs::rename(d.join("bases.away"), d.join("bases")).unwrap();
    assert!(
        child.wait().unwrap().success(),
        "{}",
        std::fs::read_to_string(&log).unwrap()
    );
    let text = std::fs::read_to_string(&base).unwrap();
    assert!(
        rotorwatch::monitor::Baseline::from_json(&text, "b.json", 50.0)
            .unwrap()
            .learned_bands()
            >= 2
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// The TCP sockets in LISTEN and the bound UDP sockets of process `pid`, as "proto addr:port"
/// (what `ss -ltnup` lists for it): its socket inodes from /proc/PID/fd matched in /proc/net.
fn listening_sockets(pid: u32) -> Vec<String> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| {
            d.filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
                .filter_map(|l| {
                    l.to_str()?
                        .strip_prefix("socket:[")?
                        .strip_suffix(']')
                        .map(String::from)
                })
                .collect()
        })
        .unwrap_or_default();
    let mut out = Vec::new();
    for (proto, listen_state) in [("tcp", "0A"), ("tcp6", "0A"), ("udp", "07"), ("udp6", "07")] {
        let table = std::fs::read_to_string(format!("/proc/{pid}/net/{proto}")).unwrap_or_default();
        for line in table.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && f[3] == listen_state && inodes.iter().any(|i| i == f[9]) {
                let (addr, port) = f[1].split_once(':').unwrap();
                let port = u16::from_str_radix(port, 16).unwrap();
                let ip = if addr.len() == 8 {
                    let v = u32::from_str_radix(addr, 16).unwrap();
                    std::net::Ipv4Addr::from(v.to_le_bytes()).to_string()
                } else {
                    addr.to_string()
                };
                out.push(format!("{proto} {ip}:{port}"));
            }
        }
    }
    out
}

/// Issue 20: plant outputs over Modbus TCP (a real tokio-modbus client on loopback): only the
/// configured listener is open; the alarm coils follow a cracked run, the input registers
/// carry the readings results.mcap records for the same window, and writing the reset coil
/// does what SIGUSR1 does (latched alarms cleared, re-raised by fresh windows).
#[test]
fn modbus_plant_outputs_follow_a_cracked_run_and_the_reset_coil_resets() {
    use tokio_modbus::client::{Reader, Writer};
    let d = dir("modbus");
    let port = free_port();
    let cfg = d.join("c.toml");
    // Full analysis on one worker: about 1.3 s a window, so the reset is seen before M of N
    // fresh windows re-raise it.
    std::fs::write(&cfg, format!("[workers]\ncount = 1\n[analysis]\nscalograms = false\n[plant]\nmodbus_tcp = \"{port}\"\nmax_connections = 2\n")).unwrap();
    let sc = d.join("crack.toml");
    std::fs::write(&sc, "name = \"crack\"\nseed = 5\nduration_s = 80.0\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[36.0, 0.0], [36.01, 0.2], [44.0, 0.4]]\n[interference]\nenabled = true\n").unwrap();
    let out = d.join("run");
    let mut daemon = bin()
        .args(scenario_run(&cfg, &sc, &rig("mb"), &out, &d.join("b.json")))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let (at_danger, regs, after_reset) = rt.block_on(async {
        let t0 = Instant::now();
        let mut ctx = loop {
            match tokio_modbus::client::tcp::connect(addr).await {
                Ok(c) => break c,
                Err(_) if t0.elapsed() < Duration::from_secs(30) => {
                    tokio::time::sleep(Duration::from_millis(50)).await
                }
                Err(e) => panic!("no Modbus server on {addr}: {e}"),
            }
        };
        assert_eq!(
            listening_sockets(daemon.id()),
            vec![format!("tcp 127.0.0.1:{port}")],
            "only the configured listener"
        );
        // plant.max_connections = 2: a second client is served, a third is closed at accept,
        // and the place comes back when the second leaves.
        let mut second = tokio_modbus::client::tcp::connect(addr).await.unwrap();
        assert!(second.read_coils(16, 1).await.unwrap().is_ok());
        let mut third = tokio_modbus::client::tcp::connect(addr).await.unwrap();
        assert!(
            third.read_coils(16, 1).await.is_err(),
            "a third connection is refused"
        );
        drop((second, third));
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut again = tokio_modbus::client::tcp::connect(addr).await.unwrap();
        assert!(again.read_coils(16, 1).await.unwrap().is_ok());
        drop(again);
        // Channel 0 (disk2_x): coils 16 alert, 17 danger, 18 not OK, 19 bearing.
        let at_danger = loop {
            let c = ctx.read_coils(16, 4).await.unwrap().unwrap();
            if c[1] {
                break c;
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "no danger coil");
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        let regs = ctx.read_input_registers(0, 9).await.unwrap().unwrap();
        ctx.write_single_coil(0, true).await.unwrap().unwrap();
        let t1 = Instant::now();
        let after_reset = loop {
            let c = ctx.read_coils(16, 2).await.unwrap().unwrap();
            if !c[0] {
                break c;
            }
            assert!(
                t1.elapsed() < Duration::from_secs(2),
                "the reset coil did not clear the alarm"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        };
        // Unmapped addresses are refused, not invented.
        assert!(ctx.read_input_registers(9, 1).await.unwrap().is_err());
        (at_danger, regs, after_reset)
    });
    let status = daemon.wait().unwrap();
    assert!(status.success());
    assert_eq!((at_danger[0], at_danger[2]), (true, false));
    assert_eq!(after_reset, vec![false, false]);
    assert_eq!((regs[0], regs[7]), (3, 0), "danger, in um");
    // The registers are the judged window's tracker record, in hundredths of um.
    let tr = records(&out, "/tracker/disk2_x");
    let rec = tr
        .iter()
        .find(|t| {
            t["level"] == "danger"
                && ((t["amp_2x"].as_f64().unwrap() * 1e8).round() as u16 == regs[2])
        })
        .unwrap_or_else(|| panic!("no danger record with 2X {} (x 0.01 um)", regs[2]));
    assert_eq!(
        (rec["amp_1x"].as_f64().unwrap() * 1e8).round() as u16,
        regs[1]
    );
    assert_eq!(
        (rec["deviation"].as_f64().unwrap() * 1e8).round() as u16,
        regs[3]
    );
    assert!((regs[5] as f64 - 2000.0).abs() <= 1.0, "{} rpm", regs[5]);
    let a = alerts(&out);
    let reset_at = a
        .iter()
        .position(|a| {
            a["kind"] == "cleared"
                && a["message"]
                    .as_str()
                    .unwrap()
                    .contains("latched alarm reset")
        })
        .expect("the reset is on the alert stream");
    assert!(
        a[reset_at..]
            .iter()
            .any(|a| a["kind"] == "raised" && a["channel"] == "disk2_x"),
        "fresh windows raise it again: {a:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Issue 20: the Foxglove live view. A WebSocket client speaking the Foxglove protocol
/// (`foxglove.sdk.v1`, what the SDK 0.30 server speaks: advertise, subscribe, binary message data) subscribes to a running
/// daemon's topics and receives every alert, orders and tracker record of the run, each equal
/// to what results.mcap holds; only the configured listener is open.
#[test]
fn foxglove_live_view_sends_what_results_mcap_records() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::{client::IntoClientRequest, Message};
    let d = dir("foxglove");
    let port = free_port();
    let cfg = light_config(
        &d,
        &format!("[live]\nfoxglove_ws = \"{port}\"\n[recording]\nraw = \"always\"\n"),
    );
    let sc = d.join("short.toml");
    std::fs::write(
        &sc,
        "name = \"short\"\nseed = 9\nduration_s = 16.0\n[speed]\nrpm = 2000.0\n",
    )
    .unwrap();
    let out = d.join("run");
    // Real time: 4 windows over 16 s, so the client is subscribed before the first.
    let mut args = scenario_run(&cfg, &sc, &rig("fx"), &out, &d.join("b.json"));
    let pace = args.iter().position(|a| a == "max").unwrap();
    args[pace] = "realtime".into();
    let log = std::fs::File::create(d.join("daemon.log")).unwrap();
    let mut daemon = bin()
        .args(&args)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    let topics = [
        "/alerts",
        "/orders/disk2_x",
        "/tracker/disk2_x",
        "/waveform/disk2_x",
    ];
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let got: BTreeMap<String, Vec<(u64, serde_json::Value)>> = rt.block_on(async {
        let t0 = Instant::now();
        let mut ws = loop {
            let mut req = format!("ws://127.0.0.1:{port}")
                .into_client_request()
                .unwrap();
            req.headers_mut()
                .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
            match tokio_tungstenite::connect_async(req).await {
                Ok((ws, _)) => break ws,
                Err(_) if t0.elapsed() < Duration::from_secs(30) => {
                    tokio::time::sleep(Duration::from_millis(50)).await
                }
                Err(e) => panic!("no live view on port {port}: {e}"),
            }
        };
        assert_eq!(
            listening_sockets(daemon.id()),
            vec![format!("tcp 127.0.0.1:{port}")],
            "only the configured listener"
        );
        let mut subs: BTreeMap<u32, String> = BTreeMap::new();
        let mut got: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
        while let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(60), ws.next()).await {
            match m {
                Message::Text(t) => {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if v["op"] == "advertise" {
                        let mut s = vec![];
                        for c in v["channels"].as_array().unwrap() {
                            let topic = c["topic"].as_str().unwrap();
                            if topics.contains(&topic) {
                                assert_eq!(
                                    (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
                                    (Some("json"), Some("jsonschema")),
                                    "{c}"
                                );
                                let id = subs.len() as u32 + 1;
                                subs.insert(id, topic.to_string());
                                s.push(serde_json::json!({"id": id, "channelId": c["id"]}));
                            }
                        }
                        if !s.is_empty() {
                            ws.send(Message::Text(
                                serde_json::json!({"op": "subscribe", "subscriptions": s})
                                    .to_string()
                                    .into(),
                            ))
                            .await
                            .unwrap();
                        }
                    }
                }
                Message::Binary(b) if b.first() == Some(&1) => {
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                    let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    got.entry(subs[&sub].clone())
                        .or_default()
                        .push((t, serde_json::from_slice(&b[13..]).unwrap()));
                }
                Message::Close(_) => break,
                _ => {}
            }
        }
        got
    });
    assert!(daemon.wait().unwrap().success());
    // The waveform: each block is the raw recording's disk2_x, decimated 8x by the whole-signal
    // resampler, at the block's time.
    let (mut raw, mut t_raw) = (Vec::<f64>::new(), None);
    for f in run_files(&out, FileKind::Raw) {
        for m in RawReader::open(&f).unwrap() {
            if let Ok(RawMessage::Block { block, .. }) = m {
                if block.sensor == "disk2_x" {
                    t_raw.get_or_insert(block.first_sample_time_ns);
                    raw.extend(block.samples.iter().map(|&v| f64::from(v)));
                }
            }
        }
    }
    let reference = rotorwatch::dsp::resample::Resampler::new(8192.0, 1024.0).process(&raw);
    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let blocks = got.get("/waveform/disk2_x").expect("waveform blocks");
    assert!(
        blocks.len() >= 20,
        "16 s of 0.5 s blocks, less the first ones before the client subscribed: {}",
        blocks.len()
    );
    for (t, b) in blocks {
        assert_eq!(
            (
                b["rate_hz"].as_f64(),
                b["units"].as_str(),
                b["time_ns"].as_u64()
            ),
            (Some(1024.0), Some("m"), Some(*t))
        );
        let at = ((*t - t_raw.unwrap()) as f64 * 1024.0 / 1e9).round() as usize;
        let s = b["samples"].as_array().unwrap();
        assert_eq!(s.len(), 512);
        for (k, v) in s.iter().enumerate() {
            assert!(
                (v.as_f64().unwrap() - reference[at + k]).abs() <= 1e-5 * scale,
                "block at {t} ns, sample {k}"
            );
        }
    }
    for &topic in &topics[..3] {
        let want = records(&out, topic);
        let live: Vec<&serde_json::Value> = got
            .get(topic)
            .map(|v| v.iter().map(|x| &x.1).collect())
            .unwrap_or_default();
        assert!(!want.is_empty(), "{topic}: nothing recorded");
        assert_eq!(
            live,
            want.iter().collect::<Vec<_>>(),
            "{topic}: the live view sends what results.mcap holds"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Kills the processes it names if the test fails, so a failed test leaves none running.
struct ReapOnPanic(Vec<u32>);

impl Drop for ReapOnPanic {
    fn drop(&mut self) {
        if std::thread::panicking() {
            for p in &self.0 {
                let _ = Command::new("kill")
                    .args(["-KILL", &p.to_string()])
                    .status();
            }
        }
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The JSON lines a `rotorwatch fleet --json` process printed so far.
fn fleet_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Waits for the first fleet line `pred` accepts.
fn wait_fleet(
    path: &Path,
    secs: f64,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> (serde_json::Value, Instant) {
    let t0 = Instant::now();
    loop {
        if let Some(l) = fleet_lines(path).into_iter().find(|l| pred(l)) {
            return (l, Instant::now());
        }
        assert!(
            t0.elapsed().as_secs_f64() < secs,
            "no {what} within {secs} s:\n{}",
            std::fs::read_to_string(path).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A `rotorwatch fleet --json` process (stdout `d/<name>.jsonl`), once it follows its key.
fn fleet_process(d: &Path, name: &str, args: &[&str]) -> (Child, PathBuf) {
    let (out, err) = (
        d.join(format!("{name}.jsonl")),
        d.join(format!("{name}.log")),
    );
    let child = bin()
        .args(["fleet", "--json", "--table-s", "0.5"])
        .args(args)
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    wait_for_text(&err, "fleet: following", 30.0);
    (child, out)
}

fn fleet_alerts(lines: &[serde_json::Value], rig: &str) -> Vec<serde_json::Value> {
    lines
        .iter()
        .filter(|l| l["event"] == "alert" && l["envelope"]["rig"] == rig)
        .map(|l| l["envelope"]["record"].clone())
        .collect()
}

/// Issue 20: the fleet over Zenoh on loopback, real processes. One `rotorwatch fleet` (a Zenoh
/// router listening on loopback) follows rigs a (peer) and b (client) through cracked runs:
/// every alert of both arrives, in order, equal to each rig's results.mcap, and the fleet
/// historian holds them too; both status queryables answer. Then rig c is killed with -9 and
/// leaves the fleet table within 2 s (its socket closes with it), and rig d is frozen with
/// SIGSTOP and leaves within twice its 2 s lease (a host that vanishes without closing).
#[test]
fn fleet_follows_two_rigs_in_order_answers_status_and_sees_a_killed_rig_leave() {
    let d = dir("fleet");
    let port = free_port();
    let hist = d.join("historian.mcap");
    let (mut fleet, lines) = fleet_process(
        &d,
        "fleet",
        &[
            "--mode",
            "router",
            "--orders",
            "--listen",
            &port.to_string(),
            "--record",
            hist.to_str().unwrap(),
        ],
    );
    let mut reap = ReapOnPanic(vec![fleet.id()]);
    assert_eq!(
        listening_sockets(fleet.id()),
        vec![format!("tcp 127.0.0.1:{port}")],
        "the fleet listens only where told"
    );
    let conf = |name: &str, mode: &str, extra: &str| {
        light_config_as(&d, name, "", &format!("[fleet]\nsite = \"lab\"\nzenoh = {{ mode = \"{mode}\", connect = [\"tcp/127.0.0.1:{port}\"]{extra} }}\n"))
    };
    let scenario = |name: &str, seed: u64| {
        let p = d.join(name);
        std::fs::write(&p, format!("name = \"crack\"\nseed = {seed}\nduration_s = 72.0\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[36.0, 0.0], [36.01, 0.4]]\n")).unwrap();
        p
    };
    let (ra, rb) = (rig("fla"), rig("flb"));
    let runs: Vec<(String, PathBuf, Child)> = [(&ra, "peer", 5u64), (&rb, "client", 6)]
        .into_iter()
        .map(|(r, mode, seed)| {
            let out = d.join(format!("run_{r}"));
            let cfg = conf(&format!("{r}.toml"), mode, "");
            let sc = scenario(&format!("{r}_sc.toml"), seed);
            let c = bin()
                .args(scenario_run(
                    &cfg,
                    &sc,
                    r,
                    &out,
                    &d.join(format!("{r}.json")),
                ))
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(d.join(format!("{r}.log"))).unwrap())
                .spawn()
                .unwrap();
            (r.clone(), out, c)
        })
        .collect();
    reap.0.extend(runs.iter().map(|r| r.2.id()));
    for (r, out, mut c) in runs {
        assert!(
            c.wait().unwrap().success(),
            "rig {r}: {}",
            std::fs::read_to_string(d.join(format!("{r}.log"))).unwrap_or_default()
        );
        // The rig's last alerts are sent before its session closes.
        wait_fleet(&lines, 10.0, "the rig leaving", |l| {
            l["event"] == "left" && l["rig"] == r.as_str()
        });
        let want = alerts(&out);
        assert!(
            want.iter().any(|a| a["kind"] == "raised"),
            "rig {r} raised an alert: {want:?}"
        );
        let all = fleet_lines(&lines);
        assert_eq!(
            fleet_alerts(&all, &r),
            want,
            "rig {r}: every alert, in order, as results.mcap holds it"
        );
        let seqs: Vec<u64> = all
            .iter()
            .filter(|l| l["event"] == "alert" && l["envelope"]["rig"] == r.as_str())
            .map(|l| l["envelope"]["seq"].as_u64().unwrap())
            .collect();
        assert!(
            seqs.windows(2).all(|w| w[0] < w[1]),
            "rig {r}: envelope numbers rise: {seqs:?}"
        );
        let status: Vec<&serde_json::Value> = all
            .iter()
            .filter(|l| l["event"] == "status" && l["status"]["rig"] == r.as_str())
            .map(|l| &l["status"])
            .collect();
        let last = status
            .iter()
            .rev()
            .find(|s| !s["last_window"].is_null())
            .unwrap_or_else(|| panic!("rig {r}: no status with a window: {status:?}"));
        assert_eq!(last["site"], "lab");
        assert!(
            last["baseline"]["learned_bands"].as_u64().unwrap() >= 1
                && last["baseline"]["age_s"].as_f64().unwrap() >= 0.0,
            "{last}"
        );
        assert!(
            ["learning", "normal", "alert", "danger"].contains(&last["state"].as_str().unwrap())
        );
        for ch in ["disk2_x", "disk2_y"] {
            let got: Vec<serde_json::Value> = all
                .iter()
                .filter(|l| {
                    l["event"] == "orders"
                        && l["envelope"]["rig"] == r.as_str()
                        && l["key"]
                            .as_str()
                            .unwrap()
                            .ends_with(&format!("/orders/{ch}"))
                })
                .map(|l| l["envelope"]["record"].clone())
                .collect();
            assert_eq!(
                got,
                records(&out, &format!("/orders/{ch}")),
                "rig {r}: every window's orders of {ch}"
            );
        }
    }

    // Liveliness: c killed with -9, d frozen (its lease set to 2 s in a Zenoh config file).
    let lease = d.join("lease.json5");
    std::fs::write(
        &lease,
        "{ transport: { link: { tx: { lease: 2000, keep_alive: 4 } } } }",
    )
    .unwrap();
    let long = d.join("long.toml");
    std::fs::write(
        &long,
        "name = \"long\"\nseed = 7\nduration_s = 600.0\n[speed]\nrpm = 2000.0\n",
    )
    .unwrap();
    let (rc, rd) = (rig("flc"), rig("fld"));
    let mut live: Vec<Child> = [
        (&rc, ""),
        (&rd, format!(", config = \"{}\"", lease.display()).as_str()),
    ]
    .iter()
    .map(|(r, extra)| {
        let cfg = conf(&format!("{r}.toml"), "peer", extra);
        let mut args = scenario_run(
            &cfg,
            &long,
            r,
            &d.join(format!("run_{r}")),
            &d.join(format!("{r}.json")),
        );
        args[6] = "realtime".into();
        bin()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    })
    .collect();
    reap.0.extend(live.iter().map(|c| c.id()));
    for r in [&rc, &rd] {
        wait_fleet(&lines, 30.0, "the rig joining", |l| {
            l["event"] == "joined" && l["rig"] == r.as_str()
        });
        wait_fleet(&lines, 10.0, "its status", |l| {
            l["event"] == "status" && l["status"]["rig"] == r.as_str()
        });
    }
    for c in &live {
        assert_eq!(listening_sockets(c.id()), Vec::<String>::new(), "a rig connecting to the fleet listens nowhere (no TCP listener, no scouting UDP socket)");
    }
    let t_kill = Instant::now();
    assert!(Command::new("kill")
        .args(["-KILL", &live[0].id().to_string()])
        .status()
        .unwrap()
        .success());
    let (_, t_left) = wait_fleet(&lines, 10.0, "the killed rig leaving", |l| {
        l["event"] == "left" && l["rig"] == rc.as_str()
    });
    let killed_s = (t_left - t_kill).as_secs_f64();
    let t_stop = Instant::now();
    assert!(Command::new("kill")
        .args(["-STOP", &live[1].id().to_string()])
        .status()
        .unwrap()
        .success());
    let (_, t_gone) = wait_fleet(&lines, 15.0, "the frozen rig leaving", |l| {
        l["event"] == "left" && l["rig"] == rd.as_str()
    });
    let frozen_s = (t_gone - t_stop).as_secs_f64();
    eprintln!("liveliness: killed rig left after {killed_s:.3} s, frozen rig after {frozen_s:.3} s (lease 2 s)");
    assert!(killed_s < 2.0, "a killed rig leaves at once: {killed_s} s");
    assert!(
        (1.0..4.5).contains(&frozen_s),
        "a frozen rig leaves when its 2 s lease runs out: {frozen_s} s"
    );
    for c in live.iter_mut() {
        let _ = Command::new("kill")
            .args(["-KILL", &c.id().to_string()])
            .status();
        let _ = c.wait();
    }

    // The historian: finished on SIGTERM, every alert of both rigs under /<site>/<rig>/alerts.
    assert!(Command::new("kill")
        .args(["-TERM", &fleet.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert!(fleet.wait().unwrap().success());
    let data = std::fs::read(&hist).unwrap();
    assert!(
        mcap::Summary::read(&data).unwrap().is_some(),
        "the historian is finished"
    );
    let mut by_topic: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.schema.as_ref().unwrap().encoding, "jsonschema");
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(serde_json::from_slice(&m.data).unwrap());
    }
    for r in [&ra, &rb] {
        assert_eq!(
            by_topic[&format!("/lab/{r}/alerts")],
            alerts(&d.join(format!("run_{r}"))),
            "historian: rig {r}'s alerts"
        );
        assert!(
            by_topic.contains_key(&format!("/lab/{r}/status"))
                && by_topic.contains_key(&format!("/lab/{r}/orders/disk2_x"))
        );
    }
    assert!(by_topic["/fleet/rigs"]
        .iter()
        .any(|e| e["rig"] == rc.as_str() && e["alive"] == false));
    let _ = std::fs::remove_dir_all(&d);
}

/// Issue 20: the fleet over TLS with a self-made CA on loopback (Zenoh's TLS link, configured
/// by a Zenoh config file): a rig that trusts the CA delivers its alerts; one that does not is
/// refused and never joins.
#[test]
fn fleet_over_tls_delivers_to_a_rig_that_trusts_the_ca_only() {
    if Command::new("openssl")
        .arg("version")
        .output()
        .map(|o| !o.status.success())
        .unwrap_or(true)
    {
        eprintln!("SKIP fleet_over_tls: no openssl command here to make the test certificates");
        return;
    }
    let d = dir("fleet_tls");
    let sh = |cmd: &str| {
        assert!(
            Command::new("sh")
                .arg("-c")
                .arg(cmd)
                .current_dir(&d)
                .output()
                .unwrap()
                .status
                .success(),
            "{cmd}"
        )
    };
    sh("openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 -subj /CN=rotorwatch-test-ca 2>/dev/null");
    sh("openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr -subj /CN=localhost 2>/dev/null");
    std::fs::write(d.join("san.ext"), "subjectAltName=DNS:localhost\n").unwrap();
    sh("openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem -days 2 -extfile san.ext 2>/dev/null");
    let other = dir("fleet_tls_other");
    let sh2 = |cmd: &str| {
        assert!(
            Command::new("sh")
                .arg("-c")
                .arg(cmd)
                .current_dir(&other)
                .output()
                .unwrap()
                .status
                .success(),
            "{cmd}"
        )
    };
    sh2("openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 -subj /CN=another-ca 2>/dev/null");
    let port = free_port();
    let server = d.join("server.json5");
    std::fs::write(&server, format!("{{ transport: {{ link: {{ tls: {{ listen_private_key: \"{0}/server.key\", listen_certificate: \"{0}/server.pem\" }} }} }} }}", d.display())).unwrap();
    let (mut fleet, lines) = fleet_process(
        &d,
        "fleet",
        &[
            "--listen",
            &format!("tls/127.0.0.1:{port}"),
            "--zenoh-config",
            server.to_str().unwrap(),
        ],
    );
    let _reap = ReapOnPanic(vec![fleet.id()]);
    let run = |name: &str, ca: &Path| {
        let client = d.join(format!("{name}.json5"));
        std::fs::write(
            &client,
            format!(
                "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: \"{}\" }} }} }} }}",
                ca.display()
            ),
        )
        .unwrap();
        let cfg = light_config_as(
            &d,
            &format!("{name}.toml"),
            "",
            &format!(
                "[fleet]\nzenoh = {{ connect = [\"tls/localhost:{port}\"], config = \"{}\" }}\n",
                client.display()
            ),
        );
        let out = d.join(format!("run_{name}"));
        let sc = short_scenario(&d, 40.0, 30.0);
        let log = ok(&bin()
            .args(scenario_run(
                &cfg,
                &sc,
                name,
                &out,
                &d.join(format!("{name}.json")),
            ))
            .output()
            .unwrap());
        (out, log)
    };
    let (trusted, untrusted) = (rig("tlsok"), rig("tlsno"));
    let (out, log) = run(&trusted, &d.join("ca.pem"));
    let want = alerts(&out);
    assert!(!want.is_empty());
    // The property first: every alert the rig recorded reaches the fleet. A loaded CI host may
    // take seconds to drain it, so the bound is generous and the rig's log is shown if it fails.
    let t0 = Instant::now();
    while fleet_alerts(&fleet_lines(&lines), &trusted).len() < want.len()
        && t0.elapsed() < Duration::from_secs(30)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        fleet_alerts(&fleet_lines(&lines), &trusted),
        want,
        "over TLS, every alert; the rig's log:\n{log}"
    );
    // Then the rig leaves: at once when its close gets through, at the latest when the default
    // 10 s lease runs out (the bound covers that, so the test states delivery, not timing; the
    // timing is the plain-TCP fleet test's claim).
    let (_, t_left) = wait_fleet(&lines, 25.0, "the trusted rig leaving", |l| {
        l["event"] == "left" && l["rig"] == trusted.as_str()
    });
    eprintln!(
        "the trusted rig left {:.3} s after its alerts were all in",
        (t_left - t0).as_secs_f64()
    );
    run(&untrusted, &other.join("ca.pem"));
    std::thread::sleep(Duration::from_millis(500));
    assert!(Command::new("kill")
        .args(["-TERM", &fleet.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert!(fleet.wait().unwrap().success());
    let all = fleet_lines(&lines);
    assert_eq!(
        fleet_alerts(&all, &trusted),
        want,
        "over TLS, every alert, once"
    );
    assert!(
        all.iter()
            .all(|l| l["rig"] != untrusted.as_str() && l["envelope"]["rig"] != untrusted.as_str()),
        "a rig that does not trust the fleet's certificate never joins"
    );
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&other);
}

/// Issue 22: with `[depth]` on, every raised crack alert is followed, five windows on, by a
/// `depth` alert with the depth the twin's table gives its 2X change. The table is built once per
/// band on its own thread and cached beside the baseline (0640); a restart reads it (no build), a
/// changed twin model builds a new one, and a damaged cache file is named and built around,
/// never overwritten.
#[test]
fn a_raised_crack_alert_is_followed_by_its_depth_from_a_cached_twin_table() {
    use std::os::unix::fs::PermissionsExt;
    let d = dir("depth");
    let cfg = light_config(&d, "[depth]\nenabled = true\n");
    let base = d.join("b.json");
    let scenario = |name: &str, seed: u64, extra: &str| {
        let p = d.join(name);
        std::fs::write(&p, format!("name = \"{name}\"\nseed = {seed}\nduration_s = 72.0\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[40.0, 0.0], [40.01, 0.2]]\n{extra}")).unwrap();
        p
    };
    let r = rig("depth");
    let run = |name: &str, sc: &Path| -> (Vec<serde_json::Value>, String) {
        let out = d.join(name);
        let log = ok(&bin()
            .args(scenario_run(&cfg, sc, &r, &out, &base))
            .output()
            .unwrap());
        let all = alerts(&out);
        let raised: Vec<&serde_json::Value> =
            all.iter().filter(|a| a["kind"] == "raised").collect();
        let depth: Vec<serde_json::Value> = all
            .iter()
            .filter(|a| a["kind"] == "depth")
            .cloned()
            .collect();
        assert!(
            all.iter()
                .filter(|a| a["kind"] != "depth")
                .all(|a| a["depth_estimate"].is_null()),
            "only depth alerts carry a depth"
        );
        assert_eq!(
            depth.iter().map(|a| &a["channel"]).collect::<Vec<_>>(),
            raised.iter().map(|a| &a["channel"]).collect::<Vec<_>>(),
            "one depth alert per raised crack alert"
        );
        for (dp, ra) in depth.iter().zip(&raised) {
            assert_eq!(
                dp["window_seq"].as_u64().unwrap(),
                ra["window_seq"].as_u64().unwrap() + 4,
                "the raised window and four more: {dp}"
            );
        }
        (depth, log)
    };
    let tables = || -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with(&format!("{r}.depth-"))
            })
            .collect();
        v.sort();
        v
    };
    let check = |depth: &[serde_json::Value], what: &str| {
        assert!(
            !depth.is_empty(),
            "{what}: the 20 % crack is raised and its depth follows"
        );
        for a in depth {
            assert!(
                a["message"].as_str().unwrap().contains("crack depth"),
                "{a}"
            );
            let e = &a["depth_estimate"];
            let (depth, lo, hi) = (
                e["depth"].as_f64().unwrap_or(f64::NAN),
                e["lo"].as_f64().unwrap_or(f64::NAN),
                e["hi"].as_f64().unwrap_or(f64::NAN),
            );
            assert!(
                (depth - 0.2).abs() <= 0.05 && lo <= 0.2 && 0.2 <= hi && e["beyond_table"] == false,
                "{what}: {} at window {}: {e}",
                a["channel"],
                a["window_seq"]
            );
        }
    };
    let (depth, log) = run("first", &scenario("first.toml", 5, ""));
    check(&depth, "first run");
    assert!(log.contains("Depth table built from the twin"), "{log}");
    let first = tables();
    assert_eq!(first.len(), 1, "one table for the one band: {first:?}");
    assert_eq!(
        std::fs::metadata(&first[0]).unwrap().permissions().mode() & 0o777,
        0o640
    );
    let cached = std::fs::read(&first[0]).unwrap();

    // A restart on the learned baseline: the band's table is read back, not built.
    let (depth, log) = run("again", &scenario("again.toml", 6, ""));
    check(&depth, "restart");
    assert!(
        !log.contains("Depth table built"),
        "the cached table is read: {log}"
    );
    assert_eq!(tables(), first);

    // The twin model changes (the crack's place on its element): a new table.
    let (depth, log) = run(
        "moved",
        &scenario("moved.toml", 7, "position_ratio = 0.3\n"),
    );
    assert!(log.contains("Depth table built"), "{log}");
    assert_eq!(tables().len(), 2);
    assert!(
        !depth.is_empty() && depth.iter().all(|a| a["depth_estimate"].is_object()),
        "{depth:?}"
    );

    // A damaged cache file: named in the log, the table built in memory, the file left as it is.
    std::fs::write(&first[0], b"{ not a table").unwrap();
    let (depth, log) = run("damaged", &scenario("damaged.toml", 8, ""));
    check(&depth, "damaged cache");
    assert!(
        log.contains(first[0].file_name().unwrap().to_str().unwrap())
            && log.contains("not a depth table"),
        "{log}"
    );
    assert_eq!(
        std::fs::read(&first[0]).unwrap(),
        b"{ not a table",
        "a file that is not ours to replace stays"
    );
    assert_ne!(cached, b"{ not a table");

    // Without [depth] the field is there and null; bad depth keys are named.
    let plain = light_config_as(&d, "plain.toml", "", "");
    let out = d.join("plain");
    ok(&bin()
        .args(scenario_run(
            &plain,
            &scenario("plain.toml_sc", 9, ""),
            &r,
            &out,
            &base,
        ))
        .output()
        .unwrap());
    let all = alerts(&out);
    assert!(
        all.iter().any(|a| a["kind"] == "raised")
            && all.iter().all(|a| a["kind"] != "depth"
                && a.get("depth_estimate") == Some(&serde_json::Value::Null)),
        "{all:?}"
    );
    for (text, key) in [
        ("[depth]\ndepths = [0.3, 0.1]\n", "depth.depths"),
        (
            "[source]\nkind = \"live\"\n[depth]\nenabled = true\n",
            "depth.scenario",
        ),
    ] {
        let bad = d.join("bad_depth.toml");
        std::fs::write(&bad, text).unwrap();
        let o = bin()
            .args(["check-config", bad.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(key) && err.contains("bad_depth.toml"),
            "{text}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_sequential_rule_in_the_daemon_raises_within_five_windows_of_the_crack_and_keeps_its_model_over_a_restart(
) {
    let d = dir("seqrule");
    let cfg = light_config(&d, "[tracker]\nrule = \"sequential\"\n");
    let run = |name: &str| {
        ok(&bin()
            .args([
                "run",
                "--pace",
                "max",
                "--config",
                cfg.to_str().unwrap(),
                "--rig",
                &rig(name),
                "--out",
                d.join(name).to_str().unwrap(),
                "--baseline",
                d.join("b.json").to_str().unwrap(),
            ])
            .output()
            .unwrap());
        alerts(&d.join(name))
    };
    let first = run("learn");
    let learned: Vec<_> = first
        .iter()
        .filter(|a| {
            a["kind"] == "learned"
                && a["message"]
                    .as_str()
                    .unwrap()
                    .contains("sequential model learned")
        })
        .collect();
    assert_eq!(
        learned.len(),
        2,
        "one model per displacement channel: {first:?}"
    );
    assert!(
        learned
            .iter()
            .all(|a| a["message"].as_str().unwrap().contains("order 2")),
        "{learned:?}"
    );
    // The crack appears at 10 % at 72 s (window 18) and grows: its innovations pass the clip
    // (4 SD), so the evidence passes 10 in the fourth or fifth cracked window (measured at I =
    // 100: the window from 84 s). Alert, never danger.
    let raised: Vec<_> = first
        .iter()
        .filter(|a| a["kind"] == "raised" && a["voted"] != true)
        .collect();
    assert_eq!(raised.len(), 2, "one per channel: {raised:?}");
    for a in &raised {
        assert!(
            a["message"]
                .as_str()
                .unwrap()
                .contains("departs from its predicted breathing"),
            "{a}"
        );
        assert!(
            a["evidence"]
                .as_array()
                .unwrap()
                .iter()
                .any(|l| l.as_str().unwrap().starts_with("sequential rule: evidence")),
            "{a}"
        );
        assert_eq!(a["level"], "alert");
        let t = a["start_s"].as_f64().unwrap();
        assert!((72.0..=88.0).contains(&t), "sequential raise at {t} s: {a}");
    }
    // Every judged window's record carries the evidence; the baseline file the model.
    let recs = records(&d.join("learn"), "/tracker/disk2_x");
    let judged = recs
        .iter()
        .filter(|r| r["seq_statistic"].is_number())
        .count();
    assert!(
        judged >= 20,
        "{judged} windows with the sequential statistic"
    );
    assert!(recs.iter().filter(|r| r["seq_change"].is_array()).count() == judged);
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("b.json")).unwrap()).unwrap();
    assert_eq!(b["version"], 6);
    assert!(
        b["channels"]["disk2_x"]
            .as_object()
            .unwrap()
            .values()
            .any(|s| s["ar"]["coef"].as_array().is_some_and(|c| c.len() == 2)),
        "{}",
        b["channels"]["disk2_x"]
    );
    // A restart on that baseline learns nothing again and judges from its first windows (the
    // crack at 72 s is found as before).
    let second = run("again");
    assert!(
        second.iter().all(|a| !(a["kind"] == "learned"
            && a["message"].as_str().unwrap().contains("sequential model"))),
        "{second:?}"
    );
    assert!(
        second.iter().any(|a| a["kind"] == "raised"
            && a["evidence"]
                .as_array()
                .unwrap()
                .iter()
                .any(|l| l.as_str().unwrap().starts_with("sequential rule"))),
        "{second:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
