//! The study commands on a reduced suite (few seeds, short runs, small ensemble): same code as the
//! full studies, whose figures are in the README.

use std::process::Command;

fn rw(args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// An empty directory of this test process under the system's temporary one.
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("rw-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn paper_study_reports_both_methods_at_three_speeds() {
    let v = rw(&[
        "study",
        "paper",
        "--seeds",
        "3",
        "--ensemble",
        "10",
        "--json",
    ]);
    let speeds = v["speeds"].as_array().unwrap();
    assert_eq!(
        speeds
            .iter()
            .map(|s| s["rpm"].as_f64().unwrap())
            .collect::<Vec<_>>(),
        vec![1000.0, 2000.0, 3000.0]
    );
    for s in speeds {
        assert_eq!(s["seeds"], 3);
        for k in [
            "contrast_cwt",
            "contrast_fft",
            "vector_contrast_cwt",
            "vector_contrast_fft",
        ] {
            assert!(s[k].as_f64().unwrap().is_finite(), "{k}: {s}");
        }
        // Against the keyphasor the crack moves the 2X vector across the misalignment's scatter.
        assert!(s["vector_contrast_cwt"].as_f64().unwrap() > 3.0, "{s}");
        // The 40 % crack raises the mean 2X at every speed with this rig's misalignment phase.
        assert!(
            s["cracked_2x_cwt"]["mean_um"].as_f64().unwrap()
                > s["healthy_2x_cwt"]["mean_um"].as_f64().unwrap(),
            "{s}"
        );
    }
}

/// On another rig assembly the crack's 2X opposes the misalignment's: the amplitude falls with
/// the crack (a negative contrast), while the vector contrast still separates the groups.
#[test]
fn on_assembly_2_the_crack_lowers_the_2x_amplitude_and_the_vector_still_separates() {
    let v = rw(&[
        "study",
        "paper",
        "--seeds",
        "3",
        "--ensemble",
        "10",
        "--assembly-seed",
        "2",
        "--json",
    ]);
    assert_eq!(v["rig"]["assembly_seed"], 2);
    for s in v["speeds"].as_array().unwrap() {
        assert!(
            s["contrast_cwt"].as_f64().unwrap() < -1.0
                && s["contrast_fft"].as_f64().unwrap() < -1.0,
            "{s}"
        );
        assert!(
            s["vector_contrast_cwt"].as_f64().unwrap() > 3.0
                && s["vector_contrast_fft"].as_f64().unwrap() > 3.0,
            "{s}"
        );
    }
}

#[test]
fn impacts_case_the_median_ridge_keeps_the_separation_that_the_mean_and_the_fft_lose() {
    let v = rw(&[
        "study",
        "paper",
        "--seeds",
        "3",
        "--ensemble",
        "10",
        "--case",
        "impacts",
        "--json",
    ]);
    assert_eq!(v["rig"]["case"], "impacts");
    assert_eq!(v["rig"]["impacts"]["force_n"], 50.0);
    for s in v["speeds"].as_array().unwrap() {
        let (median, mean, fft) = (
            s["cwt_median"]["vector_contrast"].as_f64().unwrap(),
            s["vector_contrast_cwt"].as_f64().unwrap(),
            s["vector_contrast_fft"].as_f64().unwrap(),
        );
        // Impacts ring in the rotor band for a fraction of the window: the time median reads
        // past them, the mean of |W| and the whole-window FFT take their energy in.
        assert!(
            median > 1.5 * fft && median > 3.0 * mean,
            "median {median} fft {fft} mean {mean}: {s}"
        );
    }
}

#[test]
fn detection_study_finds_a_40pct_crack_and_counts_false_alarms() {
    let v = rw(&[
        "study",
        "detection",
        "--seeds",
        "1",
        "--depths",
        "0.4",
        "--healthy-minutes",
        "1",
        "--after-windows",
        "4",
        "--ensemble",
        "10",
        "--json",
    ]);
    for s in v["speeds"].as_array().unwrap() {
        assert_eq!(s["healthy_runs"], 1);
        assert!(s["false_alarms_per_hour"].as_f64().unwrap() >= 0.0);
        let d = &s["depths"][0];
        assert_eq!(d["runs"], 1);
        assert_eq!(d["alarm_before_onset"], 0, "{s}");
    }
}

#[test]
fn detection_study_pools_assemblies_into_a_pod_table_with_exact_intervals_and_a_figure() {
    let dir = fresh_dir("pod");
    let fig = dir.join("pod.png");
    let f = fig.to_str().unwrap();
    let args = [
        "study",
        "detection",
        "--seeds",
        "1",
        "--depths",
        "0.4",
        "--assemblies",
        "1,2",
        "--healthy-minutes",
        "0.8",
        "--after-windows",
        "4",
        "--ensemble",
        "10",
        "--json",
        "--figure",
        f,
    ];
    let v = rw(&args);
    assert_eq!(v["assemblies"].as_array().unwrap().len(), 2);
    let p = &v["pod"]["depths"][0];
    // 3 speeds x 2 assemblies, one seed each.
    assert_eq!(p["runs"], 6, "{p}");
    let (pod, lo, hi) = (
        p["pod"].as_f64().unwrap(),
        p["ci95"][0].as_f64().unwrap(),
        p["ci95"][1].as_f64().unwrap(),
    );
    assert!(lo <= pod && pod <= hi && hi <= 1.0, "{p}");
    // A 40 % crack is found on both assemblies at every speed.
    assert_eq!(pod, 1.0, "{p}");
    let (alarms, hours) = (
        v["pod"]["false_alarms"].as_u64().unwrap(),
        v["pod"]["healthy_hours"].as_f64().unwrap(),
    );
    // One healthy run per speed and assembly, 0.8 min = 12 windows of 4 s.
    assert!((hours - 6.0 * 12.0 * 4.0 / 3600.0).abs() < 1e-9, "{hours}");
    if alarms == 0 {
        assert!(
            (v["pod"]["false_alarms_per_hour_upper95"].as_f64().unwrap() * hours - 2.9957).abs()
                < 1e-3
        );
    }
    assert_eq!(&std::fs::read(&fig).unwrap()[1..4], b"PNG");
    // A saved suite draws its figure again without running.
    let saved = dir.join("suite.json");
    std::fs::write(&saved, v.to_string()).unwrap();
    let again = dir.join("again.png");
    let o = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args([
            "study",
            "detection",
            "--from-json",
            saved.to_str().unwrap(),
            "--figure",
            again.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(&std::fs::read(&again).unwrap()[1..4], b"PNG");
    // The figure is never written over a file that exists.
    let o = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(args)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("exists"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn saved_runs_judge_again_alike_and_the_sequential_rule_finds_a_10pct_crack_the_window_rule_accepts(
) {
    let dir = fresh_dir("seq");
    let obs = dir.join("runs.jsonl");
    let o = obs.to_str().unwrap();
    let suite = [
        "study",
        "detection",
        "--seeds",
        "1",
        "--depths",
        "0.1",
        "--healthy-minutes",
        "1.5",
        "--onset-window",
        "20",
        "--after-windows",
        "6",
        "--ensemble",
        "10",
        "--rules",
        "window,sequential",
        "--json",
        "--observations",
        o,
    ];
    let live = rw(&suite);
    let again = rw(&[
        "study",
        "detection",
        "--from-observations",
        o,
        "--rules",
        "window,sequential",
        "--json",
    ]);
    assert_eq!(
        live["rules"], again["rules"],
        "the saved runs judge as the live ones"
    );
    let rules = live["rules"].as_array().unwrap();
    assert_eq!(
        (rules[0]["rule"].as_str(), rules[1]["rule"].as_str()),
        (Some("window"), Some("sequential"))
    );
    let within = |r: &serde_json::Value| r["pod"]["depths"][0]["within_10"].as_u64().unwrap();
    // One run per speed: the window rule's ellipse floor (10 % of the baseline 2X) holds a 10 %
    // crack's change; the sequential rule predicts the breathing and finds it at every speed.
    assert_eq!(within(&rules[0]), 0, "{}", rules[0]["pod"]);
    assert_eq!(within(&rules[1]), 3, "{}", rules[1]["pod"]);
    for r in rules {
        assert_eq!(r["pod"]["false_alarms"], 0, "{}", r["pod"]);
        assert_eq!(r["pod"]["depths"][0]["runs"], 3);
    }
    // Every run is a line of the file.
    assert_eq!(std::fs::read_to_string(&obs).unwrap().lines().count(), 6);
    // The depth of each judged 10 % run from the twin's table (interference-free runs, another
    // seed): within 5 percentage points, the interval around the truth.
    let d = rw(&[
        "study",
        "depth",
        "--from-observations",
        o,
        "--table-depths",
        "0.05,0.1,0.15,0.2,0.3",
        "--ensemble",
        "10",
        "--json",
    ]);
    assert_eq!(d["judged"], 3, "{}", d["summary"]);
    for r in d["runs"].as_array().unwrap() {
        let e = r["estimate"]["depth"].as_f64().unwrap();
        assert!((e - 0.1).abs() <= 0.05, "{r}");
        assert!(
            r["estimate"]["lo"].as_f64().unwrap() <= e
                && e <= r["estimate"]["hi"].as_f64().unwrap(),
            "{r}"
        );
    }
    assert_eq!(
        d["tables"].as_array().unwrap().len(),
        3,
        "one table per speed"
    );
    // The file is never written over.
    let o2 = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(suite)
        .output()
        .unwrap();
    assert!(
        !o2.status.success() && String::from_utf8_lossy(&o2.stderr).contains("--observations"),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    // A damaged file is named with its line.
    let bad = dir.join("bad.jsonl");
    std::fs::write(&bad, "{\"rpm\": 2000}\n").unwrap();
    let o3 = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args([
            "study",
            "detection",
            "--from-observations",
            bad.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o3.stderr);
    assert!(
        !o3.status.success() && err.contains("bad.jsonl") && err.contains("line 1"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The cause study on one seed: a growing crack, a growing misalignment and an unbalance
/// change at each speed, judged by the daemon's tracking stage; the first raised alert of
/// each run names its cause first, a misalignment is never called a crack, and the saved
/// runs judge again alike.
#[test]
fn the_cause_study_names_crack_misalignment_and_unbalance_first() {
    let dir = fresh_dir("cause");
    let obs = dir.join("runs.jsonl");
    let o = obs.to_str().unwrap();
    let live = rw(&[
        "study",
        "cause",
        "--seeds",
        "1",
        "--ensemble",
        "8",
        "--onset-window",
        "20",
        "--after-windows",
        "16",
        "--json",
        "--observations",
        o,
    ]);
    assert_eq!(live["runs"], 9, "three changes at three speeds");
    let runs = live["runs_detail"].as_array().unwrap();
    for r in runs {
        assert!(
            r["first_raised_window"].is_u64() && r["alarm_before_onset"] == false,
            "{r}"
        );
        assert!(r["cause"].as_array().is_some_and(|c| c.len() == 3), "{r}");
    }
    assert_eq!(
        live["misalignment_reported_as_crack"], 0,
        "{}",
        live["confusion"]
    );
    assert_eq!(live["right"], 9, "{}", live["confusion"]);
    let again = rw(&["study", "cause", "--from-observations", o, "--json"]);
    assert_eq!(live["confusion"], again["confusion"]);
    assert_eq!(live["runs_detail"], again["runs_detail"]);
    // A cause suite is not a detection suite.
    let d = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(["study", "detection", "--from-observations", o])
        .output()
        .unwrap();
    assert!(
        !d.status.success() && String::from_utf8_lossy(&d.stderr).contains("study cause"),
        "{}",
        String::from_utf8_lossy(&d.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
