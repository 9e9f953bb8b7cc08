//! The crate's layers point one way. Every `crate::<module>` path in the library's sources
//! (comments aside) must name a module in a lower layer than the file's own, or the file's own
//! module; the pure kernels import no runtime crate. The order is written once, here, and
//! quoted in the README's architecture section.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Lowest first. Modules of one layer do not import each other.
const LAYERS: &[&[&str]] = &[
    &["units", "ranges"],
    &["dsp"],
    &["plot", "sigfile", "source"],
    &["twin", "monitor"],
    &["recording"],
    &["ipc"],
    &["config"],
    &["pipeline"],
];

/// Pure numeric layers: no runtime crate (no I/O, no logging, no async).
const PURE: &[&str] = &["dsp", "twin", "monitor"];
const RUNTIME_CRATES: &[&str] = &["tokio", "iceoryx2", "mcap", "tracing", "zenoh", "foxglove"];

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// The code of a source file without its comments (line comments and doc comments).
fn code_lines(text: &str) -> impl Iterator<Item = (usize, String)> + '_ {
    text.lines().enumerate().filter_map(|(i, line)| {
        let code = match line.find("//") {
            // A `//` inside a string literal is rare in paths; a line that starts a comment
            // carries no import.
            Some(at) => &line[..at],
            None => line,
        };
        (!code.trim().is_empty()).then(|| (i + 1, code.to_string()))
    })
}

/// Every `crate::<name>` a line of code names.
fn crate_paths(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        let before = rest[..at].chars().last();
        let tail = &rest[at + "crate::".len()..];
        let name: String = tail
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        // `$crate::` and `rotorwatch_crate::`-like identifiers are not our paths.
        if !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == '$')
            && !name.is_empty()
        {
            out.push(name);
        }
        rest = tail;
    }
    out
}

/// A line's use of a runtime crate, if any.
fn runtime_use(code: &str) -> Option<&'static str> {
    RUNTIME_CRATES.iter().copied().find(|k| {
        let t = code.trim_start();
        t.starts_with(&format!("use {k}::"))
            || t.starts_with(&format!("use {k};"))
            || code.match_indices(&format!("{k}::")).any(|(at, _)| {
                !code[..at]
                    .chars()
                    .last()
                    .is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':')
            })
    })
}

/// The violations of one file of top module `module`: "file:line: module -> target".
fn violations(file: &str, module: &str, text: &str) -> Vec<String> {
    let mut v = Vec::new();
    let own = layer(module);
    for (line, code) in code_lines(text) {
        for target in crate_paths(&code) {
            if target == module {
                continue;
            }
            match (own, layer(&target)) {
                (Some(a), Some(b)) if b < a => {}
                (Some(_), Some(_)) => v.push(format!(
                    "{file}:{line}: `{module}` imports `{target}`, which is not below it"
                )),
                (_, None) => v.push(format!("{file}:{line}: `{target}` is in no layer")),
                (None, _) => v.push(format!("{file}:{line}: `{module}` is in no layer")),
            }
        }
        if PURE.contains(&module) {
            if let Some(k) = runtime_use(&code) {
                v.push(format!(
                    "{file}:{line}: pure `{module}` uses the runtime crate `{k}`"
                ));
            }
        }
    }
    v
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The library's files by top module (the binary's `main.rs` and `cmd/` sit above every layer).
fn library_files() -> Vec<(String, PathBuf)> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    files
        .into_iter()
        .filter_map(|p| {
            let rel = p.strip_prefix(&src).unwrap();
            let top = rel
                .components()
                .next()?
                .as_os_str()
                .to_str()?
                .trim_end_matches(".rs")
                .to_string();
            (!matches!(top.as_str(), "main" | "cmd" | "lib")).then_some((top, p))
        })
        .collect()
}

#[test]
fn every_import_points_down_the_layers() {
    let mut all = Vec::new();
    let mut modules = BTreeSet::new();
    for (module, path) in library_files() {
        modules.insert(module.clone());
        let text = std::fs::read_to_string(&path).unwrap();
        all.extend(violations(&path.display().to_string(), &module, &text));
    }
    // Every module of the library has a layer, and every layer names a module that exists.
    for m in &modules {
        assert!(
            layer(m).is_some(),
            "src/{m} is in no layer of tests/architecture.rs"
        );
    }
    for m in LAYERS.iter().flat_map(|l| l.iter()) {
        assert!(modules.contains(*m), "layer module `{m}` does not exist");
    }
    assert!(
        all.is_empty(),
        "imports against the layers:\n{}",
        all.join("\n")
    );
}

#[test]
fn the_readme_states_the_same_order() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let line = LAYERS
        .iter()
        .map(|l| {
            l.iter()
                .map(|m| format!("`{m}`"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect::<Vec<_>>()
        .join(" < ");
    assert!(
        readme.contains(&line),
        "README.md's architecture section must state the layers as: {line}"
    );
}

#[test]
fn the_checker_catches_an_upward_import_and_ignores_comments() {
    let bad = "use crate::dsp::emd::Sift;\nuse crate::pipeline::app;\n// crate::cmd in a comment\n";
    let v = violations("src/dsp/x.rs", "dsp", bad);
    assert_eq!(v.len(), 1, "{v:?}");
    assert!(v[0].contains("`dsp` imports `pipeline`"), "{v:?}");
    assert_eq!(violations("src/pipeline/x.rs", "pipeline", bad).len(), 0);
    // Peers of one layer stay apart; a runtime crate in a pure module is caught.
    assert_eq!(
        violations(
            "src/twin/x.rs",
            "twin",
            "let t = crate::monitor::Level::Alert;"
        )
        .len(),
        1
    );
    assert_eq!(
        violations("src/monitor/x.rs", "monitor", "    tracing::info!(\"x\");").len(),
        1
    );
    assert_eq!(
        violations(
            "src/monitor/x.rs",
            "monitor",
            "let n = rotorwatch_tracing::x;"
        )
        .len(),
        0
    );
}
