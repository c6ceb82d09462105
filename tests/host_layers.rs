//! The host crate's layers: every `crate::` and `super::` path of `host-sim/src` against the
//! layer table of docs/architecture.md. A module may use its own layer and those below; the
//! table's modules import one another without a circle; clap appears in `cli` only.
//!
//! The paths are read from the source text with comments, strings and character literals
//! removed (the code generator's `crate::linalg` inside a string is the firmware's, not ours),
//! inline `mod NAME { .. }` blocks followed (so `super::` in a test module resolves), and
//! grouped imports (`use crate::{a::b, c::{d, e}}`) expanded.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const DOC: &str = include_str!("../docs/architecture.md");

/// One row of the table: the layer's rank and name, and its modules.
#[derive(Debug)]
struct Layer {
    rank: u32,
    name: String,
    modules: Vec<String>,
}

/// The rows of the `## Layers` table.
fn layers_of(doc: &str) -> Vec<Layer> {
    let mut out = Vec::new();
    let mut in_section = false;
    for line in doc.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            in_section = h.trim() == "Layers";
            continue;
        }
        if !in_section || !line.starts_with('|') {
            continue;
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let Some((rank, name)) = cells[0].split_once(' ') else {
            continue;
        };
        let Ok(rank) = rank.parse() else { continue };
        let modules = cells[1]
            .split(',')
            .map(|m| m.trim().trim_matches('`').to_string())
            .filter(|m| !m.is_empty())
            .collect();
        out.push(Layer {
            rank,
            name: name.into(),
            modules,
        });
    }
    out
}

/// The source text with comments, string literals and character literals blanked out (each
/// replaced by a space), so that only code is left.
fn code_only(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < c.len() {
        let at = |k: usize| c.get(k).copied().unwrap_or('\0');
        match c[i] {
            '/' if at(i + 1) == '/' => {
                while i < c.len() && c[i] != '\n' {
                    i += 1;
                }
            }
            '/' if at(i + 1) == '*' => {
                let mut depth = 0;
                loop {
                    if at(i) == '/' && at(i + 1) == '*' {
                        depth += 1;
                        i += 2;
                    } else if at(i) == '*' && at(i + 1) == '/' {
                        depth -= 1;
                        i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else if i >= c.len() {
                        break;
                    } else {
                        i += 1;
                    }
                }
                out.push(' ');
            }
            'r' if (at(i + 1) == '"'
                || (at(i + 1) == '#' && (at(i + 2) == '"' || at(i + 2) == '#')))
                && !(i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_')) =>
            {
                // A raw string r"..", r#".."#, ...
                let mut j = i + 1;
                let mut hashes = 0;
                while at(j) == '#' {
                    hashes += 1;
                    j += 1;
                }
                j += 1; // the opening quote
                loop {
                    if j >= c.len() {
                        break;
                    }
                    if c[j] == '"' && (0..hashes).all(|h| at(j + 1 + h) == '#') {
                        j += 1 + hashes;
                        break;
                    }
                    j += 1;
                }
                i = j;
                out.push(' ');
            }
            '"' => {
                i += 1;
                while i < c.len() && c[i] != '"' {
                    if c[i] == '\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i += 1;
                out.push(' ');
            }
            '\'' => {
                // A character literal ('x', '\n', '\u{..}') or a lifetime ('a): the latter is
                // kept as it is (it names no module).
                if at(i + 1) == '\\' {
                    let mut j = i + 2;
                    while j < c.len() && c[j] != '\'' {
                        j += 1;
                    }
                    i = j + 1;
                    out.push(' ');
                } else if at(i + 2) == '\'' {
                    i += 3;
                    out.push(' ');
                } else {
                    out.push('\'');
                    i += 1;
                }
            }
            ch => {
                out.push(ch);
                i += 1;
            }
        }
    }
    out
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Path, // ::
    Open,
    Close,
    Comma,
    Star,
    Other,
}

fn tokens(code: &str) -> Vec<Tok> {
    let c: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        let ch = c[i];
        if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push(Tok::Ident(c[start..i].iter().collect()));
            continue;
        }
        if ch.is_numeric() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                i += 1;
            }
            out.push(Tok::Other);
            continue;
        }
        i += 1;
        match ch {
            ':' if c.get(i) == Some(&':') => {
                i += 1;
                out.push(Tok::Path);
            }
            '{' => out.push(Tok::Open),
            '}' => out.push(Tok::Close),
            ',' => out.push(Tok::Comma),
            '*' => out.push(Tok::Star),
            c if c.is_whitespace() => {}
            _ => out.push(Tok::Other),
        }
    }
    out
}

/// The paths of a use tree starting at `t[i]` (an identifier), each as its segments; returns
/// them and the index after the tree.
fn use_tree(t: &[Tok], mut i: usize, prefix: &[String]) -> (Vec<Vec<String>>, usize) {
    let mut path = prefix.to_vec();
    loop {
        match t.get(i) {
            Some(Tok::Ident(s)) => {
                if s != "self" {
                    path.push(s.clone());
                }
                i += 1;
            }
            Some(Tok::Open) => {
                // A group: each item is a tree of its own under `path`.
                let mut all = Vec::new();
                i += 1;
                loop {
                    match t.get(i) {
                        Some(Tok::Close) => {
                            i += 1;
                            break;
                        }
                        Some(Tok::Comma) => i += 1,
                        Some(Tok::Ident(_) | Tok::Open) => {
                            let (paths, next) = use_tree(t, i, &path);
                            all.extend(paths);
                            i = next;
                        }
                        Some(Tok::Star) => {
                            all.push(path.clone());
                            i += 1;
                        }
                        Some(_) => i += 1,
                        None => break,
                    }
                }
                return (all, i);
            }
            Some(Tok::Star) => return (vec![path], i + 1),
            _ => return (vec![path], i),
        }
        if t.get(i) == Some(&Tok::Path) {
            i += 1;
        } else {
            return (vec![path], i);
        }
    }
}

/// The module path of a source file below `src/` (`plant/mod.rs` is `plant`, `sim/link.rs` is
/// `sim::link`).
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// Every crate-absolute module path `src` (the file of module `module`) names: `crate::` paths,
/// and `super::` paths resolved against the file's module and its inline modules.
fn paths_in(module: &[String], src: &str) -> Vec<Vec<String>> {
    let t = tokens(&code_only(src));
    let mut out = Vec::new();
    // Inline modules: (name, brace depth at which it closes).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    while i < t.len() {
        match &t[i] {
            Tok::Open => depth += 1,
            Tok::Close => {
                depth = depth.saturating_sub(1);
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
            }
            Tok::Ident(kw) if kw == "mod" => {
                if let (Some(Tok::Ident(name)), Some(Tok::Open)) = (t.get(i + 1), t.get(i + 2)) {
                    inline.push((name.clone(), depth));
                }
            }
            Tok::Ident(kw)
                if (kw == "crate" || kw == "super") && t.get(i + 1) == Some(&Tok::Path) =>
            {
                // Skip a path that is the tail of another (`$crate::`, `foo::super::`).
                let tail = i > 0 && t[i - 1] == Tok::Path;
                if !tail {
                    let mut base: Vec<String> = if kw == "crate" {
                        Vec::new()
                    } else {
                        let mut m = module.to_vec();
                        m.extend(inline.iter().map(|(n, _)| n.clone()));
                        m.pop();
                        m
                    };
                    let mut j = i + 2;
                    // super::super::...
                    while kw == "super"
                        && t.get(j) == Some(&Tok::Ident("super".into()))
                        && t.get(j + 1) == Some(&Tok::Path)
                    {
                        base.pop();
                        j += 2;
                    }
                    let (paths, next) = use_tree(&t, j, &base);
                    out.extend(paths);
                    i = next;
                    continue;
                }
            }
            _ => {}
        }
        i += 1;
    }
    out
}

/// What the check finds.
#[derive(Debug, Default)]
struct Findings {
    /// (file, its layer, the path, the path's layer) of every import running back up.
    upward: Vec<String>,
    /// Files (with code paths) that belong to no module of the table.
    unassigned: Vec<String>,
    /// Paths into the crate that name no module of the table.
    unknown: Vec<String>,
    /// Edges between the table's modules, for the circle check.
    edges: BTreeMap<String, BTreeSet<String>>,
    /// Files outside `cli` that use clap.
    clap: Vec<String>,
}

/// The entry of the table a path belongs to: the longest module that is a prefix of it.
fn entry_of<'a>(
    path: &[String],
    entries: &'a [(Vec<String>, u32)],
) -> Option<&'a (Vec<String>, u32)> {
    entries
        .iter()
        .filter(|(m, _)| m.len() <= path.len() && path[..m.len()] == m[..])
        .max_by_key(|(m, _)| m.len())
}

/// Checks `files` (path below src, text) against `layers`; `roots` are the crate root's `pub
/// use` names (e.g. `Params` for `params::Params`).
fn check(
    layers: &[Layer],
    files: &[(PathBuf, String)],
    roots: &BTreeMap<String, String>,
) -> Findings {
    let entries: Vec<(Vec<String>, u32)> = layers
        .iter()
        .flat_map(|l| {
            l.modules
                .iter()
                .map(move |m| (m.split("::").map(String::from).collect(), l.rank))
        })
        .collect();
    let name = |m: &[String]| m.join("::");
    let mut f = Findings::default();
    for (rel, src) in files {
        if rel == Path::new("lib.rs") || rel == Path::new("main.rs") {
            continue;
        }
        let module = module_of(rel);
        let paths = paths_in(&module, src);
        let code = code_only(src);
        let uses_clap = tokens(&code)
            .windows(2)
            .any(|w| w[0] == Tok::Ident("clap".into()) && w[1] == Tok::Path);
        let from = entry_of(&module, &entries);
        if uses_clap && from.is_none_or(|(m, _)| m[0] != "cli") {
            f.clap.push(rel.display().to_string());
        }
        let Some((from_m, from_rank)) = from else {
            if !paths.is_empty() {
                f.unassigned.push(rel.display().to_string());
            }
            continue;
        };
        for p in paths {
            let mut p = p;
            if let Some(first) = p.first() {
                if let Some(m) = roots.get(first) {
                    p.insert(0, m.clone());
                }
            }
            let Some((to_m, to_rank)) = entry_of(&p, &entries) else {
                f.unknown
                    .push(format!("{}: crate::{}", rel.display(), name(&p)));
                continue;
            };
            if to_rank > from_rank {
                f.upward.push(format!(
                    "{} (layer {from_rank}, `{}`) uses crate::{} (layer {to_rank}, `{}`)",
                    rel.display(),
                    name(from_m),
                    name(&p),
                    name(to_m)
                ));
            }
            if to_m != from_m {
                f.edges.entry(name(from_m)).or_default().insert(name(to_m));
            }
        }
    }
    f
}

/// A circle among `edges`, if any (as the modules in order, the first repeated at the end).
fn circle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        stack: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = stack.iter().position(|s| s == n) {
            let mut c = stack[at..].to_vec();
            c.push(n.to_string());
            return Some(c);
        }
        if done.contains(n) {
            return None;
        }
        stack.push(n.to_string());
        for m in edges.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, edges, stack, done) {
                return Some(c);
            }
        }
        stack.pop();
        done.insert(n.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for n in edges.keys() {
        if let Some(c) = visit(n, edges, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

/// host-sim/src, or the tree `FIP_HOST_SIM_SRC` names (to check another revision's).
fn src_dir() -> PathBuf {
    std::env::var_os("FIP_HOST_SIM_SRC")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../host-sim/src"))
}

fn source_files() -> Vec<(PathBuf, String)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(PathBuf, String)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
        entries.sort_by_key(|e| e.path());
        for e in entries {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).unwrap();
                out.push((p.strip_prefix(root).unwrap().to_path_buf(), text));
            }
        }
    }
    let root = src_dir();
    let mut out = Vec::new();
    walk(&root, &root, &mut out);
    out
}

/// The crate root's `pub use MODULE::NAME;` names.
fn root_names() -> BTreeMap<String, String> {
    let lib = std::fs::read_to_string(src_dir().join("lib.rs")).unwrap();
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub use ")?.strip_suffix(';'))
        .filter_map(|p| {
            let (m, n) = p.split_once("::")?;
            Some((n.to_string(), m.to_string()))
        })
        .collect()
}

fn assert_clean(f: &Findings) {
    assert!(
        f.upward.is_empty(),
        "imports running back up the layers:\n{}",
        f.upward.join("\n")
    );
    assert!(
        f.unassigned.is_empty(),
        "files in no layer of docs/architecture.md: {:?}",
        f.unassigned
    );
    assert!(
        f.unknown.is_empty(),
        "paths to no module of the table: {:?}",
        f.unknown
    );
    assert!(f.clap.is_empty(), "clap outside cli: {:?}", f.clap);
    assert_eq!(circle(&f.edges), None, "an import circle");
}

#[test]
fn every_import_runs_down_the_layers_of_the_document() {
    let layers = layers_of(DOC);
    let names: Vec<&str> = layers.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(
        names,
        ["plant", "design", "sim", "rigs", "studies", "cli"],
        "the layer table of docs/architecture.md"
    );
    let files = source_files();
    assert!(files.len() > 50, "{} files", files.len());
    let f = check(&layers, &files, &root_names());
    assert_clean(&f);
    // Every top-level module of the crate is in the table (a new one must be placed).
    let lib = std::fs::read_to_string(src_dir().join("lib.rs")).unwrap();
    for m in lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
    {
        assert!(
            layers
                .iter()
                .flat_map(|l| &l.modules)
                .any(|e| e == m || e.starts_with(&format!("{m}::"))),
            "module {m} is in no layer of docs/architecture.md"
        );
    }
    println!("{} files; module graph: {:?}", files.len(), f.edges);
}

/// The check itself: a `use` of the CLI in the plant, a `super::` path out of a test module, a
/// grouped import, a circle and clap in a rig are each found; strings and comments are not code.
#[test]
fn the_check_finds_an_import_running_up() {
    let layers = layers_of(DOC);
    let mut files = source_files();
    let roots = root_names();
    let plant = files
        .iter_mut()
        .find(|(p, _)| p == Path::new("plant/mod.rs"))
        .unwrap();
    plant.1.push_str("\nuse crate::cli::common::PlantArg;\n");
    let f = check(&layers, &files, &roots);
    assert_eq!(f.upward.len(), 1, "{:?}", f.upward);
    assert!(
        f.upward[0].starts_with(
            "plant/mod.rs (layer 1, `plant`) uses crate::cli::common::PlantArg (layer 6"
        ),
        "{}",
        f.upward[0]
    );
    // The circle it closes (cli uses the plant).
    assert!(circle(&f.edges).is_some_and(|c| c.contains(&"plant".to_string())));

    // `src` added to the file `rel` of the tree (a new file if there is none).
    let one = |rel: &str, src: &str| {
        let mut files = source_files();
        match files.iter_mut().find(|(p, _)| p == Path::new(rel)) {
            Some((_, text)) => text.push_str(src),
            None => files.push((PathBuf::from(rel), src.to_string())),
        }
        check(&layers, &files, &roots)
    };
    // Grouped, nested, and in an expression.
    let f = one(
        "sim/extra.rs",
        "use crate::{plant::Plant, hil::{self, services::Wake}};\nfn f() { crate::telemetry::open(); }",
    );
    assert_eq!(f.upward.len(), 3, "{:?}", f.upward);
    // super:: from a file and from an inline test module of a top-level file.
    let f = one(
        "params.rs",
        "\nmod extra_tests { use super::super::cli::Cli; }",
    );
    assert_eq!(f.upward.len(), 1, "{:?}", f.upward);
    let f = one("design/extra.rs", "use super::super::sim::link;");
    assert_eq!(f.upward.len(), 1, "{:?}", f.upward);
    // Not code: a comment, a string, a raw string, a character literal next to a lifetime.
    let f = one(
        "plant/extra.rs",
        "// crate::cli\n/* crate::cli */\nconst A: &str = \"crate::cli\";\nconst B: &str = r#\"crate::cli\"#;\nfn f<'a>(c: char) -> bool { c == '{' }\n",
    );
    assert_clean(&f);
    // clap in a rig.
    let f = one("hil/extra.rs", "#[derive(clap::ValueEnum)] enum E { A }");
    assert_eq!(f.clap, ["hil/extra.rs"]);
}
