//! The MQTT output against a real broker: Debian's mosquitto, started by each test on a free
//! loopback port with its own configuration. Without mosquitto the tests skip with a message;
//! with `ROTORWATCH_PEERS=required` (CI) they fail instead.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rotorwatch::recording::index::{files_of, FileKind};

use common::bin;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw_mqtt_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// mosquitto's path, or None after saying why the test is skipped.
fn mosquitto_or_skip(test: &str) -> Option<PathBuf> {
    let found = ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists());
    if found.is_none() {
        let msg = format!("{test}: SKIPPED: no mosquitto broker (apt-get install mosquitto)");
        if std::env::var("ROTORWATCH_PEERS").as_deref() == Ok("required") {
            panic!("{msg}, but ROTORWATCH_PEERS=required");
        }
        eprintln!("{msg}");
    }
    found
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A mosquitto on `port` that keeps sessions across its restarts (persistence in `d`).
struct Broker {
    exe: PathBuf,
    conf: PathBuf,
    port: u16,
    child: Option<Child>,
}

impl Broker {
    fn start(exe: PathBuf, d: &Path) -> Self {
        let port = free_port();
        let conf = d.join("mosquitto.conf");
        let mut f = std::fs::File::create(&conf).unwrap();
        writeln!(f, "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\npersistence_location {}/\nuser root", d.display()).unwrap();
        let mut b = Self {
            exe,
            conf,
            port,
            child: None,
        };
        b.up();
        b
    }

    fn up(&mut self) {
        let child = Command::new(&self.exe)
            .args(["-c", self.conf.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        self.child = Some(child);
        let t0 = Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "mosquitto did not listen on {}",
                self.port
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Stops it as an operator would (SIGTERM: it saves its sessions).
    fn down(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status();
            let _ = c.wait();
        }
    }
}

impl Broker {
    /// A broker on TLS only (a test CA's certificate for 127.0.0.1) that takes one user.
    fn start_tls(exe: PathBuf, d: &Path, user: &str, password: &str) -> Self {
        let sh = |args: &[&str]| {
            let o = Command::new(args[0])
                .args(&args[1..])
                .current_dir(d)
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{args:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        };
        sh(&[
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=rotorwatch test CA",
        ]);
        sh(&[
            "openssl",
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            "server.key",
            "-out",
            "server.csr",
            "-subj",
            "/CN=localhost",
        ]);
        std::fs::write(
            d.join("ext.cnf"),
            "subjectAltName=IP:127.0.0.1,DNS:localhost\n",
        )
        .unwrap();
        sh(&[
            "openssl",
            "x509",
            "-req",
            "-in",
            "server.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            "server.pem",
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
        ]);
        sh(&["mosquitto_passwd", "-b", "-c", "passwd", user, password]);
        let port = free_port();
        let conf = d.join("mosquitto.conf");
        let dd = d.display();
        std::fs::write(&conf, format!("listener {port} 127.0.0.1\ncafile {dd}/ca.pem\ncertfile {dd}/server.pem\nkeyfile {dd}/server.key\nallow_anonymous false\npassword_file {dd}/passwd\nuser root\n")).unwrap();
        let mut b = Self {
            exe,
            conf,
            port,
            child: None,
        };
        b.up();
        b
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Messages a real MQTT client receives on `filter` (QoS 1, a session the broker keeps), as
/// (topic, payload JSON, retained).
type Received = Arc<Mutex<Vec<(String, serde_json::Value, bool)>>>;

fn subscribe(port: u16, filter: &str, id: &str) -> Received {
    subscribe_with(port, filter, id, |_| {})
}

/// [`subscribe`] with the client's options set by `opts` (credentials, TLS).
fn subscribe_with(
    port: u16,
    filter: &str,
    id: &str,
    opts: impl FnOnce(&mut rumqttc::MqttOptions) + Send + 'static,
) -> Received {
    let got: Received = Arc::default();
    let (g, filter, id) = (got.clone(), filter.to_string(), id.to_string());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let mut o = rumqttc::MqttOptions::new(id, "127.0.0.1", port);
            o.set_clean_session(false)
                .set_keep_alive(Duration::from_secs(5));
            opts(&mut o);
            let (client, mut ev) = rumqttc::AsyncClient::new(o, 100);
            loop {
                match ev.poll().await {
                    Ok(rumqttc::Event::Incoming(rumqttc::Packet::ConnAck(_))) => {
                        client
                            .subscribe(&filter, rumqttc::QoS::AtLeastOnce)
                            .await
                            .unwrap();
                    }
                    Ok(rumqttc::Event::Incoming(rumqttc::Packet::SubAck(_))) => {
                        let _ = ready_tx.send(());
                    }
                    Ok(rumqttc::Event::Incoming(rumqttc::Packet::Publish(p))) => {
                        let v = serde_json::from_slice(&p.payload).unwrap();
                        g.lock().unwrap().push((p.topic.clone(), v, p.retain));
                    }
                    Ok(_) => {}
                    Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
                }
            }
        });
    });
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("subscribed");
    got
}

use common::short_scenario as scenario;

fn config(d: &Path, port: u16) -> PathBuf {
    let p = d.join("mqtt.toml");
    std::fs::write(
        &p,
        format!("[analysis]\nensemble = 20\nscalograms = false\n[workers]\ncount = 1\n[mqtt]\nbroker = \"{port}\"\nsite = \"plant7\"\nstatus_interval_s = 1.0\n"),
    )
    .unwrap();
    p
}

/// The `/alerts` of a run's results files.
fn results_alerts(run: &Path) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for f in files_of(run, FileKind::Results).unwrap() {
        let data = std::fs::read(&f).unwrap();
        out.extend(
            mcap::MessageStream::new(&data)
                .unwrap()
                .map(|m| m.unwrap())
                .filter(|m| m.channel.topic == "/alerts")
                .map(|m| serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()),
        );
    }
    out
}

/// The alerts received, once each (QoS 1 may repeat one), in the order they first came.
fn received_alerts(got: &Received, topic: &str) -> Vec<serde_json::Value> {
    let mut seen = std::collections::BTreeSet::new();
    got.lock()
        .unwrap()
        .iter()
        .filter(|(t, _, _)| t == topic)
        .filter(|(_, v, _)| seen.insert(v["sequence"].as_u64().unwrap()))
        .map(|(_, v, _)| v.clone())
        .collect()
}

fn wait_until(secs: f64, what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed().as_secs_f64() < secs,
            "no {what} within {secs} s"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn every_alert_of_a_cracked_run_reaches_the_broker_in_order_and_equals_the_results() {
    let Some(exe) = mosquitto_or_skip("mqtt_cracked_run") else {
        return;
    };
    let d = dir("cracked");
    let broker = Broker::start(exe, &d);
    let r = format!("m{}a", std::process::id() % 100000);
    let got = subscribe(
        broker.port,
        &format!("rotorwatch/plant7/{r}/#"),
        &format!("sub-{r}"),
    );
    let sc = scenario(&d, 60.0, 36.0);
    let run = d.join("run");
    ok(&bin()
        .args([
            "run",
            "--config",
            config(&d, broker.port).to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
        ])
        .args(["--pace", "max", "--rig", &r, "--out", run.to_str().unwrap()])
        .args(["--baseline", d.join("b.json").to_str().unwrap()])
        .output()
        .unwrap());
    let want = results_alerts(&run);
    assert!(
        want.iter().any(|a| a["kind"] == "raised"),
        "the crack is raised: {want:?}"
    );
    let topic = format!("rotorwatch/plant7/{r}/alert");
    wait_until(10.0, "every alert on the broker", || {
        received_alerts(&got, &topic).len() >= want.len()
    });
    assert_eq!(
        received_alerts(&got, &topic),
        want,
        "MQTT alerts = results.mcap /alerts, in order"
    );
    // The retained status: running while it ran, stopped at its clean exit.
    let status = format!("rotorwatch/plant7/{r}/status");
    wait_until(10.0, "the stopped status", || {
        got.lock()
            .unwrap()
            .iter()
            .any(|(t, v, _)| *t == status && v["state"] == "stopped")
    });
    let states: Vec<String> = got
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _, _)| *t == status)
        .map(|(_, v, _)| v["state"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        states.first().map(String::as_str),
        Some("running"),
        "{states:?}"
    );
    // A late subscriber gets the retained status at once.
    let late = subscribe(broker.port, &status, &format!("late-{r}"));
    wait_until(5.0, "the retained status", || {
        !late.lock().unwrap().is_empty()
    });
    let (_, v, retained) = late.lock().unwrap()[0].clone();
    assert!(
        retained && v["state"] == "stopped" && v["rig"] == r.as_str(),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_broker_that_goes_away_and_comes_back_loses_no_alert() {
    let Some(exe) = mosquitto_or_skip("mqtt_broker_restart") else {
        return;
    };
    let d = dir("restart");
    let mut broker = Broker::start(exe, &d);
    let r = format!("m{}b", std::process::id() % 100000);
    let topic = format!("rotorwatch/plant7/{r}/alert");
    let got = subscribe(broker.port, &topic, &format!("sub-{r}"));
    // A live daemon fed a 60 s cracked recording at 4x: alerts come over about 15 s.
    let sc = scenario(&d, 60.0, 36.0);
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
    let run = d.join("run");
    let log = d.join("daemon.log");
    let mut daemon = bin()
        .args([
            "run",
            "--live",
            "--config",
            config(&d, broker.port).to_str().unwrap(),
            "--rig",
            &r,
        ])
        .args([
            "--out",
            run.to_str().unwrap(),
            "--baseline",
            d.join("b.json").to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    wait_until(30.0, "the daemon waiting for frames", || {
        std::fs::read_to_string(&log)
            .unwrap_or_default()
            .contains("Waiting for the first frame")
    });
    let mut feed = bin()
        .args([
            "feed",
            rec.to_str().unwrap(),
            "--rig",
            &r,
            "--speedup",
            "4",
            "--wait-s",
            "30",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The broker goes away once the first alerts are through, and comes back 3 s later.
    wait_until(30.0, "a first alert", || {
        !received_alerts(&got, &topic).is_empty()
    });
    let unix_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64
    };
    let decided =
        || std::fs::read_to_string(run.join("alerts.jsonl")).map_or(0, |t| t.lines().count());
    let down_ns = unix_ns();
    broker.down();
    // It stays away until the daemon has decided two more alerts (alerts.jsonl is written as
    // they come), and at least 3 s.
    let before = decided();
    std::thread::sleep(Duration::from_secs(3));
    wait_until(60.0, "alerts decided while the broker is down", || {
        decided() >= before + 2
    });
    broker.up();
    let up_ns = unix_ns();
    assert!(feed.wait().unwrap().success(), "the feed ran to its end");
    std::thread::sleep(Duration::from_secs(2));
    let _ = Command::new("kill")
        .args(["-INT", &daemon.id().to_string()])
        .status();
    assert!(
        daemon.wait().unwrap().success(),
        "{}",
        std::fs::read_to_string(&log).unwrap()
    );
    let want = results_alerts(&run);
    assert!(want.iter().any(|a| a["kind"] == "raised"), "{want:?}");
    wait_until(15.0, "every alert after the restart", || {
        received_alerts(&got, &topic).len() >= want.len()
    });
    assert_eq!(
        received_alerts(&got, &topic),
        want,
        "no alert lost across the broker's restart"
    );
    // The case is the one that matters: alerts were decided while the broker was away.
    let during = want
        .iter()
        .filter(|a| (down_ns..up_ns).contains(&a["decision_time_ns"].as_u64().unwrap()))
        .count();
    assert!(
        during > 0,
        "no alert came while the broker was down: {want:?}"
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains("MQTT: lost the broker") && text.matches("MQTT: connected").count() >= 2,
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn alerts_go_over_tls_with_a_password_and_a_wrong_password_is_refused_and_said() {
    let Some(exe) = mosquitto_or_skip("mqtt_tls_password") else {
        return;
    };
    let d = dir("tls");
    let broker = Broker::start_tls(exe, &d, "rig7", "s3cret");
    let r = format!("m{}c", std::process::id() % 100000);
    let topic = format!("rotorwatch/plant7/{r}/alert");
    let ca = std::fs::read(d.join("ca.pem")).unwrap();
    let got = subscribe_with(broker.port, &topic, &format!("sub-{r}"), move |o| {
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
        o.set_credentials("rig7", "s3cret");
        o.set_transport(rumqttc::Transport::tls(ca, None, None));
    });
    let sc = scenario(&d, 60.0, 36.0);
    let run = |name: &str, password: &str| {
        std::fs::write(d.join(format!("{name}.pw")), format!("{password}\n")).unwrap();
        let cfg = d.join(format!("{name}.toml"));
        std::fs::write(&cfg, format!("[analysis]\nensemble = 20\nscalograms = false\n[workers]\ncount = 1\n[mqtt]\nbroker = \"127.0.0.1:{}\"\nsite = \"plant7\"\nusername = \"rig7\"\npassword_file = \"{}\"\ntls = true\nca_file = \"{}\"\n", broker.port, d.join(format!("{name}.pw")).display(), d.join("ca.pem").display())).unwrap();
        let out = d.join(name);
        let o = bin()
            .args([
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--scenario",
                sc.to_str().unwrap(),
            ])
            .args(["--pace", "max", "--rig", &r, "--out", out.to_str().unwrap()])
            .args([
                "--baseline",
                d.join(format!("{name}.json")).to_str().unwrap(),
            ])
            .output()
            .unwrap();
        ok(&o);
        (out, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (out, _) = run("good", "s3cret");
    let want = results_alerts(&out);
    assert!(want.iter().any(|a| a["kind"] == "raised"), "{want:?}");
    wait_until(10.0, "every alert over TLS", || {
        received_alerts(&got, &topic).len() >= want.len()
    });
    assert_eq!(received_alerts(&got, &topic), want);
    // A wrong password: the run goes on, the log says the broker refused, nothing arrives.
    let before = got.lock().unwrap().len();
    let (_, log) = run("bad", "guess");
    assert!(log.contains("MQTT: cannot reach the broker"), "{log}");
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(
        got.lock().unwrap().len(),
        before,
        "a refused client published nothing"
    );
    let _ = std::fs::remove_dir_all(&d);
}
