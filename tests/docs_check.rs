//! The documents against what they describe, so that a page cannot drift from the code:
//!
//! - README.md is a front page: at most 150 lines;
//! - every relative link and image of README.md, CHANGELOG.md, docs/ and examples/python
//!   resolves (file and `#anchor`);
//! - docs/cli.md lists every option and argument of every `host-sim` command's `--help`, and
//!   nothing the binary does not have;
//! - every run.csv and sweep.csv column and every summary.json key of real runs (`run`, `hil`
//!   lockstep and realtime, `pil` on both boards, `sweep`) is in docs/cli.md, and every parameter
//!   of a summary (`params.*`) in docs/model.md's table, whose values are the nominal file's;
//! - the eight-case table of the README is what `host-sim paper` writes now, through the one
//!   measured file `host-sim/docs/paper-table.md`, of which the README's and docs/results.md's
//!   marked blocks are exact copies.
//!
//! Each failure names what is missing and where it goes. `FIP_DOCS_UPDATE=1 cargo test -p
//! fip-tests --test docs_check` reruns the whole `host-sim paper` study, rewrites
//! `host-sim/docs/paper-table.md` (with the date, machine and commit of the run) and its figures,
//! and the marked blocks.
//!
use fip_tests::{host_sim, host_sim_bin, out_dir, unique_rig};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    fip_host_sim::firmware_image::workspace_root()
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Fails with every problem found, one a line.
fn report(what: &str, problems: &[String]) {
    assert!(
        problems.is_empty(),
        "{what}: {} problem(s):\n  - {}",
        problems.len(),
        problems.join("\n  - ")
    );
}

// ---------------------------------------------------------------------------------------------
// Markdown

/// The documents checked: the README, the changelog, every page under docs/, the examples'.
fn documents() -> Vec<PathBuf> {
    let r = root();
    let mut out = vec![r.join("README.md"), r.join("CHANGELOG.md")];
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "md") {
                out.push(p);
            }
        }
    }
    walk(&r.join("docs"), &mut out);
    out.push(r.join("examples/python/README.md"));
    out
}

/// The lines of `text` outside fenced code blocks, with their 1-based numbers.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut fenced = false;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            out.push((i + 1, line));
        }
    }
    out
}

/// `line` without its inline code spans.
fn without_code(line: &str) -> String {
    let mut out = String::new();
    let mut code = false;
    for c in line.chars() {
        if c == '`' {
            code = !code;
        } else if !code {
            out.push(c);
        }
    }
    out
}

/// The targets of the inline links and images of `line` (`[text](target)`).
fn link_targets(line: &str) -> Vec<String> {
    let line = without_code(line);
    let mut out = Vec::new();
    let mut rest = line.as_str();
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        let Some(end) = after.find(')') else { break };
        let target = after[..end].split_whitespace().next().unwrap_or("");
        out.push(target.to_string());
        rest = &after[end..];
    }
    out
}

/// GitHub's anchor of a heading: lower case, punctuation but `-` and `_` dropped, spaces to `-`.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of the headings of `text` (a repeated heading gets `-1`, `-2`, ... as GitHub does).
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = BTreeSet::new();
    for (_, line) in prose_lines(text) {
        let t = line.trim_start();
        if t.starts_with('#') {
            let s = slug(t.trim_start_matches('#'));
            let n = seen.entry(s.clone()).or_insert(0);
            out.insert(if *n == 0 {
                s.clone()
            } else {
                format!("{s}-{n}")
            });
            *n += 1;
        }
    }
    out
}

/// The README's longest length (lines): a front page; the detail goes into docs/.
const README_MAX_LINES: usize = 150;

#[test]
fn the_readme_is_a_front_page() {
    let n = read("README.md").lines().count();
    assert!(
        n <= README_MAX_LINES,
        "README.md has {n} lines, more than {README_MAX_LINES}: move the detail into a page \
         of docs/ and link to it"
    );
}

/// The README's first run works as written: its `host-sim run` command, run in a fresh
/// directory, prints the lines the README shows (the plot's line after them) and writes the
/// files it names.
#[test]
fn the_readme_first_run_prints_what_it_shows() {
    let text = read("README.md");
    let cmd = text
        .lines()
        .find(|l| l.contains("--bin host-sim -- run "))
        .expect("README.md: no `cargo run ... --bin host-sim -- run` line");
    let args: Vec<&str> = cmd
        .split(" -- ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .collect();
    let after = &text[text.find(cmd).unwrap()..];
    let start = after
        .find("```text\n")
        .expect("README.md: no ```text block with the first run's output after its command")
        + "```text\n".len();
    let block = &after[start..];
    let shown: Vec<&str> = block[..block.find("```").unwrap()].lines().collect();
    let dir = out_dir("docs-first-run");
    let o = std::process::Command::new(host_sim_bin())
        .args(&args)
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the README's first run `host-sim {}` failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8(o.stdout).unwrap();
    let printed: Vec<&str> = stdout.lines().collect();
    assert!(
        shown.len() >= printed.len() && shown[..printed.len()] == printed[..],
        "README.md shows the first run printing\n{}\nbut `host-sim {}` prints\n{}",
        shown.join("\n"),
        args.join(" "),
        stdout
    );
    let out = args
        .iter()
        .position(|a| *a == "--out")
        .map(|i| args[i + 1])
        .expect("the first run names its --out");
    for f in ["run.csv", "summary.json"] {
        let p = Path::new(out).join(f);
        assert!(
            text.contains(&p.display().to_string()),
            "README.md does not name {}",
            p.display()
        );
        assert!(
            dir.join(&p).is_file(),
            "the first run wrote no {}",
            p.display()
        );
    }
}

#[test]
fn every_relative_link_and_image_resolves() {
    let r = root();
    let mut problems = Vec::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        let rel_doc = doc.strip_prefix(&r).unwrap().display().to_string();
        for (n, line) in prose_lines(&text) {
            for target in link_targets(line) {
                if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                let (path, anchor) = match target.split_once('#') {
                    Some((p, a)) => (p, Some(a)),
                    None => (target.as_str(), None),
                };
                let file = if path.is_empty() {
                    doc.clone()
                } else {
                    doc.parent().unwrap().join(path)
                };
                if !file.exists() {
                    problems.push(format!("{rel_doc}:{n}: link to {target}: no such file"));
                    continue;
                }
                if let Some(a) = anchor {
                    if file.extension().is_some_and(|e| e == "md") {
                        let t = std::fs::read_to_string(&file).unwrap();
                        if !anchors(&t).contains(a) {
                            problems.push(format!(
                                "{rel_doc}:{n}: link to {target}: no heading with anchor #{a}"
                            ));
                        }
                    }
                }
            }
        }
    }
    report("links", &problems);
}

/// The top-level directories of the repository a path in a document may start with.
const TOP_DIRS: [&str; 7] = [
    "firmware/",
    "host-sim/",
    "shared/",
    "tests/",
    "examples/",
    "docs/",
    ".ci/",
];

/// A path segment that stands for a name the reader chooses (`DIR`, `docs/NAME.md`).
fn is_placeholder(segment: &str) -> bool {
    let stem = segment.split('.').next().unwrap_or("");
    [
        "NAME", "DIR", "CASE", "MODE", "BOARD", "KEY", "FILE", "ELF", "OUT", "N", "K",
    ]
    .contains(&stem)
}

/// Every code span of the prose that is a path in the repository (`firmware/src/lqg.rs`,
/// `host-sim/params/`; a span with a space, a wildcard or a placeholder is not one) exists:
/// a module moved or renamed shows in the pages that point to it.
#[test]
fn every_path_a_document_names_exists() {
    let r = root();
    let mut problems = Vec::new();
    for doc in documents() {
        let rel = doc.strip_prefix(&r).unwrap().display().to_string();
        let text = std::fs::read_to_string(&doc).unwrap();
        for (n, line) in prose_lines(&text) {
            for span in code_spans(line) {
                let is_path = TOP_DIRS.iter().any(|d| span.starts_with(d))
                    && !span.contains(|c: char| c.is_whitespace() || "*?<>{}|=".contains(c))
                    && !span.split('/').any(is_placeholder);
                if is_path && !r.join(span.trim_end_matches(':')).exists() {
                    problems.push(format!("{rel}:{n}: `{span}`: no such file or directory"));
                }
            }
        }
    }
    report("paths in the documents", &problems);
}

/// The first cell of every table row of `lines` (separator rows left out).
fn first_cells<'a>(lines: impl Iterator<Item = &'a str>) -> Vec<String> {
    lines
        .filter(|l| l.trim_start().starts_with('|'))
        .filter_map(|l| {
            let cells: Vec<&str> = l.trim().trim_matches('|').split('|').collect();
            let first = cells.first()?.trim();
            (!first.chars().all(|c| c == '-' || c == ':')).then(|| first.to_string())
        })
        .collect()
}

/// The code spans of `cell`.
fn code_spans(cell: &str) -> Vec<String> {
    cell.split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, s)| s.to_string())
        .collect()
}

/// The sections of a page: heading line -> the lines up to the next heading of the same level
/// (`level` hashes) or higher.
fn sections(text: &str, level: usize) -> Vec<(String, Vec<String>)> {
    let mark = "#".repeat(level) + " ";
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for (_, line) in prose_lines(text) {
        let hashes = line.chars().take_while(|&c| c == '#').count();
        if line.starts_with(&mark) {
            out.push((line[mark.len()..].trim().to_string(), Vec::new()));
        } else if hashes > 0 && hashes < level && line.chars().nth(hashes) == Some(' ') {
            out.push((String::new(), Vec::new()));
        } else if let Some((_, body)) = out.last_mut() {
            body.push(line.to_string());
        }
    }
    out
}

/// The lines of the `## heading` section of `text` that starts with `heading`.
fn section<'a>(secs: &'a [(String, Vec<String>)], heading: &str) -> &'a [String] {
    &secs
        .iter()
        .find(|(h, _)| h.starts_with(heading))
        .unwrap_or_else(|| panic!("no section `## {heading}`"))
        .1
}

// ---------------------------------------------------------------------------------------------
// The command line

/// What `host-sim ARGS --help` lists: its subcommands (under `Commands:`), its options
/// (`--name`) and its arguments (`NAME`), `--help` and `--version` left out.
struct Help {
    commands: Vec<String>,
    options: BTreeSet<String>,
    arguments: BTreeSet<String>,
}

fn help(args: &[&str]) -> Help {
    let mut a = args.to_vec();
    a.push("--help");
    let o = host_sim(&a);
    assert!(o.status.success(), "host-sim {a:?} failed");
    let text = String::from_utf8(o.stdout).unwrap();
    let mut h = Help {
        commands: Vec::new(),
        options: BTreeSet::new(),
        arguments: BTreeSet::new(),
    };
    let mut part = "";
    for line in text.lines() {
        if !line.starts_with(' ') && line.ends_with(':') {
            part = line;
            continue;
        }
        let t = line.trim_start();
        let indent = line.len() - t.len();
        match part {
            "Commands:" if indent == 2 => {
                let name = t.split_whitespace().next().unwrap_or("");
                if !name.is_empty() && name != "help" {
                    h.commands.push(name.to_string());
                }
            }
            "Options:" if t.starts_with('-') && indent <= 6 => {
                let t = t
                    .strip_prefix("-h, ")
                    .or(t.strip_prefix("-V, "))
                    .unwrap_or(t);
                if let Some(name) = t.strip_prefix("--") {
                    let name: String = name
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                        .collect();
                    if name != "help" && name != "version" {
                        h.options.insert(format!("--{name}"));
                    }
                }
            }
            "Arguments:" if indent == 2 && (t.starts_with('<') || t.starts_with('[')) => {
                let name: String = t[1..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                h.arguments.insert(name);
            }
            _ => {}
        }
    }
    h
}

/// docs/cli.md's options (`--name`) and arguments (`NAME`) of each `## host-sim NAME` section,
/// with the rows of the option group a section includes (`<!-- options: GROUP -->`).
fn documented_cli() -> BTreeMap<String, (BTreeSet<String>, BTreeSet<String>)> {
    let text = read("docs/cli.md");
    let secs = sections(&text, 2);
    let tokens = |body: &[String]| {
        let (mut opts, mut args) = (BTreeSet::new(), BTreeSet::new());
        for cell in first_cells(body.iter().map(String::as_str)) {
            for span in code_spans(&cell) {
                if let Some(rest) = span.strip_prefix("--") {
                    let name: String = rest
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                        .collect();
                    opts.insert(format!("--{name}"));
                } else if !span.is_empty()
                    && span.chars().all(|c| c.is_ascii_uppercase() || c == '_')
                {
                    args.insert(span);
                }
            }
        }
        (opts, args)
    };
    let mut groups = BTreeMap::new();
    for (_, body) in &secs {
        for line in body {
            if let Some(g) = line.trim().strip_prefix("<!-- option-group: ") {
                groups.insert(g.trim_end_matches("-->").trim().to_string(), tokens(body));
            }
        }
    }
    let mut out = BTreeMap::new();
    for (heading, body) in &secs {
        let Some(name) = heading
            .strip_prefix("`host-sim ")
            .and_then(|h| h.strip_suffix('`'))
        else {
            continue;
        };
        let (mut opts, args) = tokens(body);
        for line in body {
            if let Some(g) = line.trim().strip_prefix("<!-- options: ") {
                let g = g.trim_end_matches("-->").trim();
                let (gopts, _) = groups
                    .get(g)
                    .unwrap_or_else(|| panic!("docs/cli.md: no option group {g}"));
                opts.extend(gopts.iter().cloned());
            }
        }
        out.insert(name.to_string(), (opts, args));
    }
    out
}

#[test]
fn every_option_of_the_binary_is_in_cli_md_and_no_other() {
    let top = help(&[]);
    let docs = documented_cli();
    let mut problems = Vec::new();
    for cmd in &top.commands {
        let h = help(&[cmd]);
        let Some((opts, args)) = docs.get(cmd) else {
            problems.push(format!(
                "docs/cli.md has no section `## host-sim {cmd}` (a command of `host-sim --help`)"
            ));
            continue;
        };
        for o in h.options.difference(opts) {
            problems.push(format!(
                "docs/cli.md lacks option `{o}` of `host-sim {cmd}` (in `host-sim {cmd} --help`): \
                 add a row to its section"
            ));
        }
        for o in opts.difference(&h.options) {
            problems.push(format!(
                "docs/cli.md documents `{o}` for `host-sim {cmd}`, which `host-sim {cmd} --help` \
                 does not have: remove it"
            ));
        }
        for a in h.arguments.difference(args) {
            problems.push(format!(
                "docs/cli.md lacks argument `{a}` of `host-sim {cmd}`: add a row to its section"
            ));
        }
        for a in args.difference(&h.arguments) {
            problems.push(format!(
                "docs/cli.md documents argument `{a}` for `host-sim {cmd}`, which it does not take"
            ));
        }
    }
    for cmd in docs.keys() {
        if !top.commands.contains(cmd) {
            problems.push(format!(
                "docs/cli.md documents `host-sim {cmd}`, which `host-sim --help` does not list"
            ));
        }
    }
    report("docs/cli.md against host-sim --help", &problems);
}

// ---------------------------------------------------------------------------------------------
// Files of real runs

/// The documented names of a file's table: every code span of the first cells of the section
/// `## heading` of docs/cli.md. In summary.json's tables a span `.key` continues the dotted key
/// the cell starts with (`round_trip_us.p50`, `.p99` is `round_trip_us.p99`).
fn documented_names(heading: &str) -> BTreeSet<String> {
    let text = read("docs/cli.md");
    let secs = sections(&text, 2);
    let mut out = BTreeSet::new();
    for cell in first_cells(section(&secs, heading).iter().map(String::as_str)) {
        let mut parent = String::new();
        for span in code_spans(&cell) {
            if let Some(rest) = span.strip_prefix('.') {
                out.insert(format!("{parent}.{rest}"));
            } else {
                parent = span
                    .rsplit_once('.')
                    .map_or(String::new(), |(p, _)| p.into());
                out.insert(span);
            }
        }
    }
    out
}

/// docs/model.md's parameter table: key -> value as written.
fn documented_parameters() -> BTreeMap<String, String> {
    let text = read("docs/model.md");
    let secs = sections(&text, 2);
    section(&secs, "Parameters")
        .iter()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.trim().trim_matches('|').split('|').collect();
            (
                cells[0].trim().trim_matches('`').to_string(),
                cells[1].trim().to_string(),
            )
        })
        .collect()
}

/// The dotted keys of a JSON value (objects descended into; arrays' objects as `key[].sub`).
fn keys(v: &Value, prefix: &str, out: &mut BTreeSet<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                out.insert(key.clone());
                keys(x, &key, out);
            }
        }
        Value::Array(a) => {
            for x in a {
                keys(x, &format!("{prefix}[]"), out);
            }
        }
        _ => {}
    }
}

/// Whether documented key `doc` names `key`: equal segment by segment, an upper-case segment
/// (`MODE`) standing for any one.
fn names(doc: &str, key: &str) -> bool {
    let (d, k): (Vec<&str>, Vec<&str>) = (doc.split('.').collect(), key.split('.').collect());
    d.len() == k.len()
        && d.iter().zip(&k).all(|(d, k)| {
            d == k || (!d.is_empty() && d.chars().all(|c| c.is_ascii_uppercase() || c == '_'))
        })
}

/// Whether `key` is documented: named by a documented key, or the parent of one.
fn documented(docs: &BTreeSet<String>, key: &str) -> bool {
    docs.iter().any(|d| {
        names(d, key) || {
            let segs = key.split('.').count();
            let prefix: Vec<&str> = d.split('.').take(segs).collect();
            d.split('.').count() > segs && names(&prefix.join("."), key)
        }
    })
}

/// One real run of each kind: (what ran, its run.csv or sweep.csv header, its summary.json).
struct Outputs {
    runs: Vec<(String, Vec<String>, Option<Value>)>,
    sweep: (String, Vec<String>, Value),
}

fn header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(String::from)
        .collect()
}

fn real_outputs() -> Outputs {
    let base = out_dir("docs-check");
    let dir = |n: &str| base.join(n).display().to_string();
    let mut runs = Vec::new();
    let mut run = |what: &str, args: &[&str], out: &str, ok: &[i32], with_summary: bool| {
        let mut a: Vec<&str> = args.to_vec();
        a.extend(["--out", out]);
        let o = host_sim(&a);
        let code = o.status.code().unwrap_or(-1);
        assert!(
            ok.contains(&code),
            "host-sim {a:?} exited {code}:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let p = Path::new(out);
        let summary = with_summary.then(|| fip_tests::summary(p));
        runs.push((
            format!("{what}: `host-sim {}`", a[..a.len() - 2].join(" ")),
            header(&p.join("run.csv")),
            summary,
        ));
    };
    let short = ["--duration", "0.2"];
    let (tel, _) = unique_rig("docstel");
    let ol = dir("open-loop");
    run(
        "open loop",
        &["run", "--scenario", "open-loop", "--duration", "0.1"],
        &ol,
        &[0],
        false,
    );
    let cl = dir("run");
    let mut a = vec!["run", "--controller", "coordinated"];
    a.extend(short);
    a.extend([
        "--setpoint",
        "0.05:0.01",
        "--disturbance",
        "0.1:0.001",
        "--telemetry",
        &tel,
    ]);
    run("closed loop with events and telemetry", &a, &cl, &[0], true);
    let (svc, prefix) = unique_rig("docshil");
    let hl = dir("hil");
    let mut a = vec![
        "hil",
        "--controller",
        "lqg",
        "--service",
        &svc,
        "--iox-prefix",
        &prefix,
    ];
    a.extend(short);
    run("HIL lockstep", &a, &hl, &[0], true);
    let (svc, prefix) = unique_rig("docsrt");
    let hr = dir("hil-rt");
    let mut a = vec![
        "hil",
        "--controller",
        "lqg",
        "--mode",
        "realtime",
        "--max-miss-rate",
        "1",
        "--service",
        &svc,
        "--iox-prefix",
        &prefix,
    ];
    a.extend(short);
    // The keys are the point here, not the deadlines: an overloaded machine may end it early.
    run("HIL realtime", &a, &hr, &[0, 2, 3], true);
    let mps2 = fip_tests::pil::firmware_elf();
    let stm32 =
        fip_host_sim::firmware_image::locate_for(fip_host_sim::pil::qemu::Machine::Stm32f405, None)
            .expect("the STM32 PIL image");
    for (board, elf) in [("mps2-an386", &mps2), ("stm32f405", &stm32)] {
        let out = dir(&format!("pil-{board}"));
        let e = elf.display().to_string();
        let a = [
            "pil",
            "--controller",
            "lqg",
            "--board",
            board,
            "--firmware",
            &e,
            "--duration",
            "0.1",
        ];
        run(&format!("PIL lockstep on {board}"), &a, &out, &[0], true);
    }
    let sw = dir("sweep");
    let a = [
        "sweep",
        "--grid",
        "beam.ei_nm2=1.5:2.5:2",
        "--controllers",
        "lqg",
        "--duration",
        "0.2",
        "--setpoint",
        "0.05:0.01",
        "--disturbance",
        "0.1:0.001",
        "--jobs",
        "1",
        "--out",
        &sw,
    ];
    let o = host_sim(&a);
    assert!(o.status.success(), "host-sim {a:?} failed");
    let sweep = (
        format!("sweep: `host-sim {}`", a[..a.len() - 2].join(" ")),
        header(&Path::new(&sw).join("sweep.csv")),
        fip_tests::summary(Path::new(&sw)),
    );
    Outputs { runs, sweep }
}

#[test]
fn every_column_and_summary_key_of_a_real_run_is_documented() {
    let out = real_outputs();
    let csv_docs = documented_names("run.csv");
    let sweep_docs = documented_names("sweep.csv");
    let summary_docs = documented_names("summary.json");
    let params = documented_parameters();
    // What is missing -> the runs that showed it.
    let mut problems: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut miss = |what: String, run: &str| problems.entry(what).or_default().push(run.into());
    let summary_keys = |s: &Value, run: &str, miss: &mut dyn FnMut(String, &str)| {
        let mut ks = BTreeSet::new();
        keys(s, "", &mut ks);
        for k in ks {
            if let Some(p) = k.strip_prefix("params.") {
                let is_table = s["params"]
                    .pointer(&format!("/{}", p.replace('.', "/")))
                    .is_some_and(Value::is_object);
                if !is_table && !params.contains_key(p) {
                    miss(
                        format!(
                            "summary.json key `{k}`: parameter `{p}` is not in docs/model.md's \
                             parameter table"
                        ),
                        run,
                    );
                }
            } else if !documented(&summary_docs, &k) {
                miss(
                    format!("summary.json key `{k}` is not in docs/cli.md's summary.json tables"),
                    run,
                );
            }
        }
    };
    for (run, cols, summary) in &out.runs {
        for c in cols {
            if !csv_docs.contains(c) {
                miss(
                    format!("run.csv column `{c}` is not in docs/cli.md's run.csv table"),
                    run,
                );
            }
        }
        if let Some(s) = summary {
            summary_keys(s, run, &mut miss);
        }
    }
    let (run, cols, summary) = &out.sweep;
    for c in cols {
        // An axis column is named by its key: `KEY` in the table stands for them.
        let axis = c == "theta0_deg" || params.contains_key(c.as_str());
        let named = sweep_docs.contains(c) || (axis && sweep_docs.contains("KEY"));
        if !named {
            miss(
                format!("sweep.csv column `{c}` is not in docs/cli.md's sweep.csv table"),
                run,
            );
        }
    }
    summary_keys(summary, run, &mut miss);
    let problems: Vec<String> = problems
        .into_iter()
        .map(|(what, runs)| format!("{what} (written by: {})", runs.join("; ")))
        .collect();
    report(
        "files of real runs against docs/cli.md and docs/model.md",
        &problems,
    );
}

/// A value of the parameter table as JSON (a TOML scalar: a number, a boolean, a string).
fn parse_value(s: &str) -> Value {
    match s {
        "true" => Value::Bool(true),
        "false" => Value::Bool(false),
        s if s.starts_with('"') => Value::String(s.trim_matches('"').to_string()),
        s => s
            .parse::<f64>()
            .map(Value::from)
            .unwrap_or_else(|_| Value::String(s.to_string())),
    }
}

#[test]
fn the_parameter_table_is_the_nominal_file() {
    let nominal = serde_json::to_value(fip_host_sim::Params::nominal()).unwrap();
    let mut ks = BTreeSet::new();
    keys(&nominal, "", &mut ks);
    let documented = documented_parameters();
    let mut problems = Vec::new();
    for k in &ks {
        let v = nominal
            .pointer(&format!("/{}", k.replace('.', "/")))
            .unwrap();
        if v.is_object() {
            continue;
        }
        match documented.get(k) {
            None => problems.push(format!(
                "parameter `{k}` of host-sim/params/nominal.toml is not in docs/model.md's table"
            )),
            Some(d) => {
                let same = match (parse_value(d), v) {
                    (Value::Number(a), Value::Number(b)) => a.as_f64() == b.as_f64(),
                    (a, b) => &a == b,
                };
                if !same {
                    problems.push(format!(
                        "parameter `{k}`: docs/model.md says {d}, host-sim/params/nominal.toml {v}"
                    ));
                }
            }
        }
    }
    for k in documented.keys() {
        if !ks.contains(k) {
            problems.push(format!(
                "docs/model.md documents parameter `{k}`, which nominal.toml does not have"
            ));
        }
    }
    report("docs/model.md's parameters", &problems);
}

// ---------------------------------------------------------------------------------------------
// The paper's tables

/// The measured file the tables of the README and of docs/results.md are copied from.
const PAPER_TABLE: &str = "host-sim/docs/paper-table.md";
/// The documents with marked blocks `<!-- paper-table: NAME -->` ... `<!-- /paper-table -->`.
const WITH_BLOCKS: [&str; 2] = ["README.md", "docs/results.md"];
/// The figures `host-sim paper` draws, kept beside the table.
const FIGURES: [&str; 3] = ["fig3.png", "fig4.png", "weights.png"];
/// The tables the eight cases alone give (`host-sim paper --no-sweep`).
const EIGHT_CASES: [&str; 2] = ["cases", "comparisons"];

/// The named tables of a `table.md` `host-sim paper` writes: each table (with the lines that
/// follow it up to the next table), named by its first column's heading.
fn paper_tables(text: &str) -> BTreeMap<String, String> {
    let mut out: BTreeMap<String, String> = BTreeMap::new();
    let mut current: Option<String> = None;
    let mut block: Vec<&str> = Vec::new();
    let mut flush = |name: &Option<String>, block: &mut Vec<&str>| {
        if let Some(n) = name {
            let t = block.join("\n").trim().to_string();
            out.insert(n.clone(), t);
        }
        block.clear();
    };
    let mut prev_blank = true;
    for line in text.lines() {
        if line.starts_with("| ") && prev_blank {
            flush(&current, &mut block);
            let first = line.trim_matches('|').split('|').next().unwrap().trim();
            current = Some(
                match first {
                    "case" => "cases",
                    "comparison" => "comparisons",
                    "variant" => "variants",
                    "plant" => "adaptive-loop",
                    "modal damping ratio" => "damping",
                    "Kalman W" => "estimator",
                    other => panic!(
                        "a table of host-sim paper's table.md this check does not know: `{other}` \
                         (give it a name in tests/docs_check.rs, paper_tables)"
                    ),
                }
                .to_string(),
            );
        }
        if current.is_some() {
            block.push(line);
        }
        prev_blank = line.trim().is_empty();
    }
    flush(&current, &mut block);
    out
}

/// The marked blocks of `text`: name -> content.
fn blocks(text: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut rest = text;
    while let Some(i) = rest.find("<!-- paper-table: ") {
        let after = &rest[i + "<!-- paper-table: ".len()..];
        let name_end = after.find(" -->").expect("a closed marker");
        let name = after[..name_end].to_string();
        let body = &after[name_end + " -->".len()..];
        let end = body
            .find("<!-- /paper-table -->")
            .unwrap_or_else(|| panic!("block {name} not closed"));
        out.insert(name, body[..end].trim().to_string());
        rest = &body[end..];
    }
    out
}

/// `text` with each marked block's content replaced by `tables[name]`.
fn splice(text: &str, tables: &BTreeMap<String, String>) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("<!-- paper-table: ") {
        let after = &rest[i + "<!-- paper-table: ".len()..];
        let name_end = after.find(" -->").unwrap();
        let name = &after[..name_end];
        let open = i + "<!-- paper-table: ".len() + name_end + " -->".len();
        out.push_str(&rest[..open]);
        let end = rest[open..].find("<!-- /paper-table -->").unwrap() + open;
        let table = tables
            .get(name)
            .unwrap_or_else(|| panic!("no table {name} in host-sim paper's output"));
        out.push('\n');
        out.push_str(table);
        out.push('\n');
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// `host-sim paper --link in-process [--no-sweep]` into a fresh directory: its table.md.
fn paper_run(full: bool) -> (PathBuf, String) {
    let dir = out_dir(if full {
        "docs-paper-full"
    } else {
        "docs-paper"
    });
    let d = dir.display().to_string();
    let mut a = vec!["paper", "--link", "in-process", "--out", &d];
    if !full {
        a.push("--no-sweep");
    }
    let o = host_sim(&a);
    assert!(
        o.status.success(),
        "host-sim {a:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    (dir, table)
}

/// A line saying when, where and from what the table was measured.
fn provenance_line() -> String {
    let sh = |cmd: &str| {
        std::process::Command::new("sh")
            .args(["-c", cmd])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    };
    let cpu = sh("grep -m1 'model name' /proc/cpuinfo | cut -d: -f2");
    format!(
        "<!-- Measured {} by `FIP_DOCS_UPDATE=1 cargo test -p fip-tests --test docs_check` \
         (`host-sim paper --link in-process`, debug build) at {} on {} ({} CPUs), load average \
         {}. The tables below are host-sim paper's table.md as written; README.md and \
         docs/results.md copy them. -->",
        sh("date -u '+%Y-%m-%d %H:%M UTC'"),
        fip_host_sim::provenance::GIT_COMMIT,
        cpu.trim(),
        sh("nproc"),
        sh("cut -d' ' -f1-3 /proc/loadavg"),
    )
}

/// Rewrites the measured file, its figures and the marked blocks from a full `host-sim paper`.
fn update_paper_tables() {
    let (dir, table) = paper_run(true);
    let r = root();
    std::fs::write(
        r.join(PAPER_TABLE),
        format!("{}\n\n{}", provenance_line(), table.trim_end()) + "\n",
    )
    .unwrap();
    for f in FIGURES {
        std::fs::copy(dir.join(f), r.join("host-sim/docs").join(f)).unwrap();
    }
    let tables = paper_tables(&table);
    for doc in WITH_BLOCKS {
        let text = read(doc);
        std::fs::write(r.join(doc), splice(&text, &tables)).unwrap();
    }
}

#[test]
fn the_readme_tables_are_what_host_sim_paper_writes() {
    let _ = host_sim_bin();
    if std::env::var_os("FIP_DOCS_UPDATE").is_some() {
        update_paper_tables();
    }
    const HOW: &str =
        "run `FIP_DOCS_UPDATE=1 cargo test -p fip-tests --test docs_check` (it reruns \
                       host-sim paper and rewrites host-sim/docs/paper-table.md, its figures and \
                       the marked blocks)";
    let measured = paper_tables(&read(PAPER_TABLE));
    let mut problems = Vec::new();
    for doc in WITH_BLOCKS {
        for (name, content) in blocks(&read(doc)) {
            match measured.get(&name) {
                None => problems.push(format!(
                    "{doc}: block `{name}`: no such table in {PAPER_TABLE}"
                )),
                Some(t) if t != &content => problems.push(format!(
                    "{doc}: block `{name}` is not {PAPER_TABLE}'s table: {HOW}"
                )),
                Some(_) => {}
            }
        }
    }
    let readme = blocks(&read("README.md"));
    for name in EIGHT_CASES {
        if !readme.contains_key(name) {
            problems.push(format!("README.md has no block `{name}`"));
        }
    }
    // The eight cases, computed now: the measured file must still be what the code gives.
    let (_, fresh) = paper_run(false);
    let fresh = paper_tables(&fresh);
    for name in EIGHT_CASES {
        if fresh.get(name) != measured.get(name) {
            problems.push(format!(
                "{PAPER_TABLE}'s `{name}` table is not what `host-sim paper` writes now:\n{}\n\
                 (measured:)\n{}\n{HOW}",
                fresh.get(name).map_or("(none)", String::as_str),
                measured.get(name).map_or("(none)", String::as_str),
            ));
        }
    }
    report("the paper's tables", &problems);
}

#[test]
fn the_documents_name_no_missing_file_and_no_issue() {
    let mut problems = Vec::new();
    let r = root();
    for doc in documents() {
        let rel = doc.strip_prefix(&r).unwrap().display().to_string();
        let text = std::fs::read_to_string(&doc).unwrap();
        for (n, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            // The plant's notes outside the repository (docs/model.md replaces them).
            let outside = concat!("MODEL", ".md");
            if line.contains(outside) {
                problems.push(format!(
                    "{rel}:{}: names {outside}, which the repository does not have",
                    n + 1
                ));
            }
            if names_an_issue(&lower) {
                problems.push(format!("{rel}:{}: names an issue number", n + 1));
            }
        }
    }
    report("documents", &problems);
}

/// Whether a (lower-case) line names an issue by number: `issue 12`, `issues 3 and 4`,
/// `issue #12`, `#12` alone at a word's start.
fn names_an_issue(lower: &str) -> bool {
    let digit_after = |rest: &str| {
        let rest = rest.strip_prefix('s').unwrap_or(rest).trim_start();
        let rest = rest.strip_prefix('#').unwrap_or(rest);
        rest.starts_with(|c: char| c.is_ascii_digit())
    };
    let by_word = lower
        .match_indices("issue")
        .any(|(i, _)| digit_after(&lower[i + "issue".len()..]));
    let by_hash = lower.match_indices('#').any(|(i, _)| {
        let before = lower[..i].chars().last();
        before.is_none_or(|c| c.is_whitespace() || c == '(')
            && lower[i + 1..].starts_with(|c: char| c.is_ascii_digit())
    });
    by_word || by_hash
}

#[test]
fn the_issue_pattern_finds_what_it_should() {
    for yes in [
        "see issue 12",
        "issues 3 and 4",
        "(issue #7)",
        "fixed in #23",
        "#5 says",
    ] {
        assert!(names_an_issue(yes), "{yes}");
    }
    for no in [
        "no issue here",
        "an issue with 3 modes",
        "a#1 b",
        "colour #fff",
        "step 23",
    ] {
        assert!(!names_an_issue(no), "{no}");
    }
}
