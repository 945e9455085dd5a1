//! `cargo xtask tidy`: the workspace's structural rules, checked.
//!
//! 1. The dependency rule of docs/ARCHITECTURE.md (its "Dependency rule"
//!    table): every package is listed; its normal and build dependencies on
//!    workspace crates are among those its row allows; a row may only allow
//!    crates of a lower layer (so the table itself cannot hold a cycle).
//! 2. Light crates (the table's "light" column) build none of the heavy
//!    stacks: their normal dependency trees (`cargo tree -e normal`) contain
//!    no image, TIFF, LAZ, candle, tract or ONNX Runtime package.
//! 3. No unused dependencies: each declared dependency is named in the code
//!    that can use it (`name::` or `use name`).
//! 4. No import loops inside a crate: the modules that refer to each other
//!    through `crate::` / `super::` paths, lifted to siblings of a common
//!    parent, form no cycle.
//! 5. Each library crate builds alone (`cargo check -p NAME --lib`, its own
//!    default features), and the `rerun` feature builds.
//!
//! `--no-build` skips 5 (the quick structural part, seconds).

use anyhow::{Context as _, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Packages a light crate must not build (their names in `cargo tree`).
const HEAVY: &[&str] = &[
    "image",
    "tiff",
    "laz",
    "candle-core",
    "candle-nn",
    "tract-onnx",
    "tract-core",
    "ort",
];

/// Packages an inference crate (light column "inference") must not build
/// without its `train` feature.
const TRAINING: &[&str] = &["candle-core", "candle-nn", "safetensors", "skyloc-sim"];

/// Dependencies used only for their effect on feature unification, with the
/// reason (see the root Cargo.toml).
const FEATURE_ONLY: &[(&str, &str)] = &[(
    "smallvec",
    "keeps smallvec's features the same with and without ONNX Runtime",
)];

/// Library names that differ from the package name with `-` as `_`.
const LIB_NAMES: &[(&str, &str)] = &[("kamadak-exif", "exif")];

/// `cargo xtask tidy` arguments.
#[derive(Debug, clap::Args)]
pub struct TidyArgs {
    /// Only the structural checks (1-4): no builds.
    #[arg(long)]
    pub no_build: bool,
}

/// One row of the dependency rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// Layer: a crate may depend only on crates of a lower layer.
    pub layer: u32,
    /// Workspace crates it may depend on (normal and build dependencies).
    pub allowed: BTreeSet<String>,
    /// What its normal dependency tree (default features) must be free of.
    pub light: Light,
}

/// The "light" column of the dependency rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Light {
    /// `yes`: none of [`HEAVY`].
    Yes,
    /// `inference`: none of [`TRAINING`] (training behind a feature).
    Inference,
    /// `no`: no constraint.
    No,
}

impl Light {
    /// The packages this level forbids.
    fn forbidden(self) -> &'static [&'static str] {
        match self {
            Self::Yes => HEAVY,
            Self::Inference => TRAINING,
            Self::No => &[],
        }
    }
}

/// A workspace package as `cargo metadata` declares it.
#[derive(Debug, Clone)]
pub struct Package {
    /// Package name.
    pub name: String,
    /// Folder of its manifest.
    pub dir: PathBuf,
    /// Declared dependencies: (package name, kind) with kind "normal",
    /// "build" or "dev".
    pub deps: Vec<(String, String)>,
    /// Whether it has a library target.
    pub has_lib: bool,
}

/// Run every check; fails with the list of broken rules.
pub fn run(args: &TidyArgs) -> anyhow::Result<()> {
    let root = crate::workspace_root();
    let packages = workspace_packages(&root)?;
    let arch = std::fs::read_to_string(root.join("docs/ARCHITECTURE.md"))
        .context("reading docs/ARCHITECTURE.md")?;
    let rules = parse_rules(&arch)?;
    let mut problems = Vec::new();
    problems.extend(check_dependency_rule(&packages, &rules));
    for (name, rule) in &rules {
        if rule.light != Light::No && packages.iter().any(|p| &p.name == name) {
            let tree = cargo_tree(&root, name)?;
            problems.extend(check_light(name, rule.light, &tree));
        }
    }
    for p in &packages {
        problems.extend(check_unused(p)?);
        problems.extend(check_import_loops(p)?);
    }
    eprintln!(
        "tidy: {} packages, dependency rule, light trees, unused dependencies, import loops: {}",
        packages.len(),
        if problems.is_empty() { "ok" } else { "broken" }
    );
    if problems.is_empty() && !args.no_build {
        for p in packages.iter().filter(|p| p.has_lib) {
            cargo(&root, &["check", "--quiet", "-p", &p.name, "--lib"])
                .with_context(|| format!("{} does not build alone", p.name))?;
        }
        cargo(
            &root,
            &[
                "check",
                "--quiet",
                "-p",
                "skyloc-cli",
                "--features",
                "rerun",
            ],
        )
        .context("the rerun feature does not build")?;
        eprintln!("tidy: every library crate builds alone; the rerun feature builds");
    }
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("tidy: {p}");
        }
        bail!("{} tidy rule(s) broken", problems.len());
    }
    Ok(())
}

fn cargo(root: &Path, args: &[&str]) -> anyhow::Result<()> {
    let status = Command::new(env!("CARGO"))
        .current_dir(root)
        .args(args)
        .status()
        .context("running cargo")?;
    if !status.success() {
        bail!("cargo {} failed", args.join(" "));
    }
    Ok(())
}

fn workspace_packages(root: &Path) -> anyhow::Result<Vec<Package>> {
    let out = Command::new(env!("CARGO"))
        .current_dir(root)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .output()
        .context("running cargo metadata")?;
    if !out.status.success() {
        bail!("cargo metadata failed");
    }
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let mut packages = Vec::new();
    for p in meta["packages"].as_array().into_iter().flatten() {
        let name = p["name"].as_str().unwrap_or_default().to_owned();
        let manifest = PathBuf::from(p["manifest_path"].as_str().unwrap_or_default());
        let dir = manifest.parent().map(Path::to_path_buf).unwrap_or_default();
        let deps = p["dependencies"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|d| {
                let kind = d["kind"].as_str().unwrap_or("normal").to_owned();
                (d["name"].as_str().unwrap_or_default().to_owned(), kind)
            })
            .collect();
        let has_lib = p["targets"].as_array().into_iter().flatten().any(|t| {
            t["kind"]
                .as_array()
                .into_iter()
                .flatten()
                .any(|k| k == "lib")
        });
        packages.push(Package {
            name,
            dir,
            deps,
            has_lib,
        });
    }
    packages.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(packages)
}

/// The rows of the "Dependency rule" table in docs/ARCHITECTURE.md:
/// `| crate | layer | may depend on | light |`, crates in backticks, `-`
/// for none.
pub fn parse_rules(arch: &str) -> anyhow::Result<BTreeMap<String, Rule>> {
    let start = arch
        .find("| crate | layer | may depend on | light |")
        .context("docs/ARCHITECTURE.md has no dependency-rule table")?;
    let mut rules = BTreeMap::new();
    for line in arch[start..].lines().skip(2) {
        let Some(row) = line.strip_prefix('|') else {
            break;
        };
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let [name, layer, allowed, light, ..] = cells[..] else {
            bail!("dependency rule: malformed row {line:?}");
        };
        let name = name.trim_matches('`').to_owned();
        let layer = layer
            .parse()
            .with_context(|| format!("dependency rule: layer of {name}"))?;
        let allowed = allowed
            .split(',')
            .map(|s| s.trim().trim_matches('`'))
            .filter(|s| !s.is_empty() && *s != "-")
            .map(str::to_owned)
            .collect();
        let light = match light {
            "yes" => Light::Yes,
            "inference" => Light::Inference,
            "no" => Light::No,
            other => {
                bail!("dependency rule: light of {name} is {other:?}, not yes / inference / no")
            }
        };
        rules.insert(
            name,
            Rule {
                layer,
                allowed,
                light,
            },
        );
    }
    if rules.is_empty() {
        bail!("docs/ARCHITECTURE.md: the dependency-rule table is empty");
    }
    Ok(rules)
}

/// Rule 1: every package listed, dependencies allowed, allowances downward.
pub fn check_dependency_rule(packages: &[Package], rules: &BTreeMap<String, Rule>) -> Vec<String> {
    // Workspace crates: the packages and every crate the table names.
    let ours: BTreeSet<&str> = packages
        .iter()
        .map(|p| p.name.as_str())
        .chain(rules.keys().map(String::as_str))
        .collect();
    let mut problems = Vec::new();
    for (name, rule) in rules {
        for dep in &rule.allowed {
            match rules.get(dep) {
                Some(d) if d.layer < rule.layer => {}
                Some(d) => problems.push(format!(
                    "ARCHITECTURE.md: {name} (layer {}) may not depend on {dep} (layer {})",
                    rule.layer, d.layer
                )),
                None => problems.push(format!("ARCHITECTURE.md: {name} allows unknown {dep}")),
            }
        }
    }
    for p in packages {
        let Some(rule) = rules.get(&p.name) else {
            problems.push(format!(
                "{} is not in the dependency rule of docs/ARCHITECTURE.md",
                p.name
            ));
            continue;
        };
        for (dep, kind) in &p.deps {
            if kind != "dev" && ours.contains(dep.as_str()) && !rule.allowed.contains(dep) {
                problems.push(format!(
                    "{} depends on {dep}, which the dependency rule does not allow",
                    p.name
                ));
            }
        }
    }
    problems
}

fn cargo_tree(root: &Path, package: &str) -> anyhow::Result<String> {
    let out = Command::new(env!("CARGO"))
        .current_dir(root)
        .args([
            "tree",
            "--offline",
            "-p",
            package,
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .output()
        .context("running cargo tree")?;
    if !out.status.success() {
        bail!("cargo tree -p {package} failed");
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Rule 2: no forbidden package in a light crate's tree (`cargo tree`
/// output, the crate itself on the first line).
pub fn check_light(package: &str, light: Light, tree: &str) -> Vec<String> {
    let forbidden = light.forbidden();
    let found: BTreeSet<&str> = tree
        .lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| forbidden.contains(n))
        .collect();
    let what = match light {
        Light::Yes => "light",
        Light::Inference => "inference-only without `train`",
        Light::No => "unconstrained",
    };
    found
        .into_iter()
        .map(|h| format!("{package} is {what} but its dependency tree builds {h}"))
        .collect()
}

/// The Rust sources under `dir` (recursively), sorted.
fn rust_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    if !dir.is_dir() {
        return Ok(out);
    }
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).with_context(|| d.display().to_string())? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Whether `code` names the library `lib` as a path root.
fn names_crate(code: &str, lib: &str) -> bool {
    code.match_indices(lib).any(|(i, _)| {
        let before = code[..i].chars().next_back();
        let boundary = before.is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
        let rest = &code[i + lib.len()..];
        boundary
            && (rest.starts_with("::")
                || ((code[..i].ends_with("use ") || code[..i].ends_with("use ::"))
                    && rest.starts_with([';', ' ', ':'])))
    })
}

/// Rule 3 for one package.
fn check_unused(p: &Package) -> anyhow::Result<Vec<String>> {
    let read_all = |dirs: &[&str]| -> anyhow::Result<String> {
        let mut code = String::new();
        for d in dirs {
            for f in rust_files(&p.dir.join(d))? {
                code.push_str(&std::fs::read_to_string(&f)?);
            }
        }
        let build = p.dir.join("build.rs");
        if build.is_file() {
            code.push_str(&std::fs::read_to_string(build)?);
        }
        Ok(code)
    };
    let src = read_all(&["src"])?;
    let all = read_all(&["src", "tests", "benches", "examples"])?;
    Ok(unused_deps(p, &src, &all))
}

/// The declared dependencies of `p` that its code never names.
pub fn unused_deps(p: &Package, src: &str, all: &str) -> Vec<String> {
    let mut problems = Vec::new();
    for (dep, kind) in &p.deps {
        if FEATURE_ONLY.iter().any(|(n, _)| n == dep) {
            continue;
        }
        let lib = LIB_NAMES
            .iter()
            .find(|(n, _)| n == dep)
            .map_or_else(|| dep.replace('-', "_"), |(_, l)| (*l).to_owned());
        let code = if kind == "dev" { all } else { src };
        if !names_crate(code, &lib) {
            problems.push(format!("{}: {kind} dependency {dep} is never used", p.name));
        }
    }
    problems
}

/// The module path of a source file relative to `src`: `a/b.rs` and
/// `a/b/mod.rs` are `a::b`; `lib.rs` / `main.rs` are the root.
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    if let Some(last) = parts.pop() {
        let stem = last.trim_end_matches(".rs");
        if !matches!(stem, "mod" | "lib" | "main") {
            parts.push(stem.to_owned());
        }
    }
    parts
}

/// `code` without its comments (`//` to the end of a line, docs included):
/// a link in a doc comment is not an import.
fn without_comments(code: &str) -> String {
    code.lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The code of a file before its test module (`#[cfg(test)]` followed by
/// `mod`), which may refer anywhere.
fn production_code(code: &str) -> &str {
    let mut at = 0;
    while let Some(i) = code[at..].find("#[cfg(test)]") {
        let start = at + i;
        let after = code[start + "#[cfg(test)]".len()..].trim_start();
        if after.starts_with("mod ") {
            return &code[..start];
        }
        at = start + 1;
    }
    code
}

/// The module paths a file in module `here` refers to through `crate::`
/// and `super::` paths (each as written, not yet matched to a file).
fn references(here: &[String], code: &str) -> Vec<Vec<String>> {
    let ident = |s: &str| -> Vec<String> {
        s.split("::")
            .map_while(|seg| {
                let seg: String = seg
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                (!seg.is_empty() && seg.chars().next().is_some_and(|c| c.is_lowercase()))
                    .then_some(seg)
            })
            .collect()
    };
    let mut refs = Vec::new();
    for (i, _) in code.match_indices("crate::") {
        if code[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        refs.push(ident(&code[i + "crate::".len()..]));
    }
    for (i, _) in code.match_indices("super::") {
        if code[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        let mut base = here.to_vec();
        let mut rest = &code[i..];
        while let Some(r) = rest.strip_prefix("super::") {
            base.pop();
            rest = r;
        }
        base.extend(ident(rest));
        refs.push(base);
    }
    refs
}

/// Rule 4 for one package.
fn check_import_loops(p: &Package) -> anyhow::Result<Vec<String>> {
    let src = p.dir.join("src");
    let mut files = BTreeMap::new();
    for f in rust_files(&src)? {
        let rel = f.strip_prefix(&src).unwrap_or(&f).to_path_buf();
        // Binaries other than main.rs are their own roots.
        if rel.starts_with("bin") {
            continue;
        }
        let code = std::fs::read_to_string(&f)?;
        files.insert(module_of(&rel), without_comments(production_code(&code)));
    }
    Ok(import_loops(&p.name, &files))
}

/// The cycles between sibling modules of `files` (module path -> code).
pub fn import_loops(package: &str, files: &BTreeMap<Vec<String>, String>) -> Vec<String> {
    let modules: BTreeSet<&Vec<String>> = files.keys().collect();
    // Edges between siblings: a reference from a to b becomes one from the
    // child of their common parent that holds a to the one that holds b.
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (here, code) in files {
        for r in references(here, code) {
            // The longest prefix of the path that is a module file.
            let Some(target) = (0..=r.len())
                .rev()
                .map(|n| r[..n].to_vec())
                .find(|m| modules.contains(m))
            else {
                continue;
            };
            let common = here.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common == here.len() || common == target.len() {
                continue; // a module and its ancestor or descendant
            }
            edges
                .entry(here[..=common].to_vec())
                .or_default()
                .insert(target[..=common].to_vec());
        }
    }
    let mut problems = Vec::new();
    let mut reported = BTreeSet::new();
    for start in edges.keys() {
        if let Some(cycle) = find_cycle(start, &edges) {
            let mut key = cycle.clone();
            key.sort();
            if reported.insert(key) {
                let names: Vec<String> = cycle.iter().map(|m| m.join("::")).collect();
                problems.push(format!(
                    "{package}: import loop {} -> {}",
                    names.join(" -> "),
                    names[0]
                ));
            }
        }
    }
    problems
}

/// A cycle through `start`, if any (depth-first, deterministic order).
fn find_cycle(
    start: &Vec<String>,
    edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
) -> Option<Vec<Vec<String>>> {
    fn walk(
        node: &Vec<String>,
        start: &Vec<String>,
        edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        path: &mut Vec<Vec<String>>,
        seen: &mut BTreeSet<Vec<String>>,
    ) -> bool {
        for next in edges.get(node).into_iter().flatten() {
            if next == start {
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if walk(next, start, edges, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start.clone()];
    let mut seen = BTreeSet::from([start.clone()]);
    walk(start, start, edges, &mut path, &mut seen).then_some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "\
| crate | layer | may depend on | light |
|---|---|---|---|
| `skyloc-core` | 0 | - | yes |
| `skyloc-io` | 1 | `skyloc-core` | no |
| `skyloc-icp` | 1 | `skyloc-core` | yes |
";

    fn package(name: &str, deps: &[(&str, &str)]) -> Package {
        Package {
            name: name.into(),
            dir: PathBuf::new(),
            deps: deps
                .iter()
                .map(|(n, k)| ((*n).to_owned(), (*k).to_owned()))
                .collect(),
            has_lib: true,
        }
    }

    #[test]
    fn a_dependency_the_rule_forbids_is_caught() {
        let rules = parse_rules(TABLE).unwrap();
        let ok = [
            package("skyloc-core", &[]),
            package("skyloc-io", &[("skyloc-core", "normal")]),
            package(
                "skyloc-icp",
                &[("skyloc-core", "normal"), ("skyloc-io", "dev")],
            ),
        ];
        assert_eq!(check_dependency_rule(&ok, &rules), Vec::<String>::new());
        // skyloc-icp building skyloc-io breaks the rule; so does an unlisted crate.
        let bad = [
            package("skyloc-core", &[]),
            package("skyloc-icp", &[("skyloc-io", "normal")]),
            package("skyloc-new", &[]),
        ];
        let p = check_dependency_rule(&bad, &rules);
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p[0].contains("skyloc-icp depends on skyloc-io"), "{p:?}");
        assert!(
            p[1].contains("skyloc-new is not in the dependency rule"),
            "{p:?}"
        );
        // A row allowing a crate of its own or a higher layer is refused.
        let upward = TABLE.replace(
            "| `skyloc-core` | 0 | - |",
            "| `skyloc-core` | 0 | `skyloc-io` |",
        );
        let p = check_dependency_rule(&ok, &parse_rules(&upward).unwrap());
        assert!(
            p[0].contains("skyloc-core (layer 0) may not depend on skyloc-io"),
            "{p:?}"
        );
    }

    #[test]
    fn a_heavy_package_in_a_light_tree_is_caught() {
        let tree = "skyloc-icp v0.1.0\nnalgebra v0.35.0\nimage v0.25.6\nlaz v0.13.0 (*)\n";
        assert_eq!(
            check_light("skyloc-icp", Light::Yes, tree),
            vec![
                "skyloc-icp is light but its dependency tree builds image",
                "skyloc-icp is light but its dependency tree builds laz"
            ]
        );
        assert!(
            check_light(
                "skyloc-icp",
                Light::Yes,
                "skyloc-icp v0.1.0\nimagequant v1\n"
            )
            .is_empty()
        );
        // An inference crate may build image, not candle or the simulator.
        let pose = "skyloc-pose v0.1.0\nimage v0.25.6\nskyloc-sim v0.1.0\n";
        assert_eq!(
            check_light("skyloc-pose", Light::Inference, pose),
            vec![
                "skyloc-pose is inference-only without `train` but its dependency tree builds skyloc-sim"
            ]
        );
    }

    #[test]
    fn an_unused_dependency_is_caught() {
        let p = package(
            "skyloc-x",
            &[
                ("rayon", "normal"),
                ("serde", "normal"),
                ("kamadak-exif", "normal"),
                ("tempfile", "dev"),
            ],
        );
        let src = "use rayon::prelude::*;\n// serde is mentioned in a comment only\nlet e = exif::Reader::new();";
        let all = format!("{src}\nlet d = tempfile::tempdir();");
        assert_eq!(
            unused_deps(&p, src, &all),
            vec!["skyloc-x: normal dependency serde is never used"]
        );
        assert!(names_crate("use serde;", "serde"));
        assert!(names_crate("use ::rerun as rr;", "rerun"));
        assert!(!names_crate("my_serde::x", "serde"));
    }

    #[test]
    fn an_import_loop_between_siblings_is_caught() {
        let m = |p: &str| -> Vec<String> {
            p.split("::")
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect()
        };
        let mut files = BTreeMap::from([
            (m(""), "pub mod a; pub mod b; pub mod c;".to_owned()),
            (m("a"), "use crate::b::Thing;".to_owned()),
            (m("b"), "use super::c::helper;".to_owned()),
            (m("c"), "use crate::c::inner::x; fn f() {}".to_owned()),
            (m("c::inner"), "use super::super::c::f;".to_owned()),
        ]);
        // a -> b -> c, and c with its own child: no loop.
        assert!(import_loops("x", &files).is_empty());
        // c -> a closes a -> b -> c -> a; a test module may refer anywhere.
        files.insert(m("c::inner"), "use crate::a::y;".to_owned());
        let p = import_loops("x", &files);
        assert_eq!(p, vec!["x: import loop a -> b -> c -> a"], "{p:?}");
        let code = "use crate::a;\n#[cfg(test)]\nmod tests { use crate::b; }";
        assert_eq!(production_code(code), "use crate::a;\n");
        assert_eq!(
            without_comments("//! see [`crate::b`]\nuse x; // crate::c"),
            "\nuse x; "
        );
    }
}
