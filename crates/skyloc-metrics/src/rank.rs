//! Ranking methods on a leaderboard with ties (spec-metrics section 4).
//!
//! A leaderboard gives, per method and condition, the accuracy at each
//! threshold (e.g. day / night x three thresholds = six cells).
//!
//! * **Copeland**: methods A and B are compared cell by cell; A beats B when
//!   it is higher in more cells than B is. Score = wins - losses over all
//!   other methods.
//! * **Borda**: in every cell methods are ranked (higher accuracy first,
//!   equal values share the mean rank); a method gets `n - rank` points per
//!   cell (rank 1-based). Score = total points.
//! * **Balance tie-break** (applied only inside groups of equal base
//!   score): smaller intra-condition balance ICB (mean over conditions of
//!   the population std of the method's cells in that condition) first,
//!   then smaller cross-condition balance CCB (population std of the
//!   per-condition means). Methods equal in score, ICB and CCB stay tied.

use std::path::Path;

use serde::Serialize;

use crate::error::read_text;
use crate::{Error, Result};

/// Accuracies of one method: `values[condition][threshold]` (percent).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct MethodRow {
    /// Method name.
    pub name: String,
    /// Per condition, per threshold.
    pub values: Vec<Vec<f64>>,
}

/// A leaderboard.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Leaderboard {
    /// Condition names.
    pub conditions: Vec<String>,
    /// Methods, all with the same shape.
    pub methods: Vec<MethodRow>,
}

/// Reads a CSV: `method,condition,v1,v2,...` per line (optional header
/// starting with `method`). Every method must list the same conditions in
/// the same order and the same number of values. Errors name the line.
pub fn read_leaderboard_csv(path: &Path) -> Result<Leaderboard> {
    let text = read_text(path)?;
    let mut conditions: Vec<String> = Vec::new();
    let mut methods: Vec<MethodRow> = Vec::new();
    let mut width = None;
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || (i == 0 && l.to_ascii_lowercase().starts_with("method")) {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        let (Some(m), Some(c)) = (f.first(), f.get(1)) else {
            return Err(Error::line(
                path,
                i + 1,
                "expected method,condition,values...",
            ));
        };
        let vals = f
            .iter()
            .skip(2)
            .map(|v| v.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| Error::line(path, i + 1, "a value is not a finite number"))?;
        if vals.is_empty() || width.is_some_and(|w| w != vals.len()) {
            return Err(Error::line(path, i + 1, "inconsistent number of values"));
        }
        width = Some(vals.len());
        match methods.last_mut() {
            Some(last) if last.name == *m => last.values.push(vals),
            _ => {
                if methods.iter().any(|x| x.name == *m) {
                    return Err(Error::line(
                        path,
                        i + 1,
                        format!("method '{m}' is not contiguous"),
                    ));
                }
                methods.push(MethodRow {
                    name: (*m).to_string(),
                    values: vec![vals],
                });
            }
        }
        let Some(last) = methods.last() else { continue };
        let ci = last.values.len() - 1;
        if methods.len() == 1 {
            conditions.push((*c).to_string());
        } else if conditions.get(ci).map(String::as_str) != Some(*c) {
            return Err(Error::line(
                path,
                i + 1,
                format!("condition '{c}' out of order"),
            ));
        }
    }
    let lb = Leaderboard {
        conditions,
        methods,
    };
    lb.check()?;
    Ok(lb)
}

/// Parses a leaderboard published as a Markdown pipe table, the layout of
/// the long-term visual localisation benchmark and of seed 004:
///
/// ```text
/// Method | Day | Night |
/// ---|---|---|
/// distance [m] | 0.25/0.50/5.0 | 0.25/0.50/5.0 |
/// Method 1 | 90.9/96.7/99.5 | 78.5/91.1/98.4 |
/// ```
///
/// The first row whose first cell is `Method` (any case) names the
/// conditions; the separator and rows whose cells are not all
/// `/`-separated numbers (threshold rows) are skipped; the table ends at a
/// blank line or at the next header row after data. Errors name the line.
pub fn parse_leaderboard_markdown(path: &Path, text: &str) -> Result<Leaderboard> {
    let mut conditions: Option<Vec<String>> = None;
    let mut methods: Vec<MethodRow> = Vec::new();
    let split = |l: &str| -> Vec<String> {
        let t = l.trim().trim_start_matches('|').trim_end_matches('|');
        t.split('|').map(|c| c.trim().to_string()).collect()
    };
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || !l.contains('|') {
            if methods.is_empty() {
                continue;
            }
            break;
        }
        let f = split(l);
        let first = f.first().map(String::as_str).unwrap_or("");
        if first.eq_ignore_ascii_case("method") {
            if !methods.is_empty() {
                break;
            }
            let c: Vec<String> = f.into_iter().skip(1).filter(|c| !c.is_empty()).collect();
            if c.is_empty() {
                return Err(Error::line(path, i + 1, "header row names no condition"));
            }
            conditions = Some(c);
            continue;
        }
        let Some(conds) = &conditions else { continue };
        let cells: Vec<&String> = f.iter().skip(1).take(conds.len()).collect();
        let parsed: Option<Vec<Vec<f64>>> = cells
            .iter()
            .map(|c| {
                c.split('/')
                    .map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
                    .collect::<Option<Vec<f64>>>()
            })
            .collect();
        match parsed {
            Some(values) if values.len() == conds.len() && !first.is_empty() => {
                if methods.iter().any(|m| m.name == first) {
                    return Err(Error::line(
                        path,
                        i + 1,
                        format!("duplicate method '{first}'"),
                    ));
                }
                methods.push(MethodRow {
                    name: first.to_string(),
                    values,
                });
            }
            // the separator row, rows with text cells
            _ => continue,
        }
    }
    // Threshold rows parse as numbers: drop the rows named like one.
    methods.retain(|m| !is_threshold_row(&m.name));
    let lb = Leaderboard {
        conditions: conditions
            .ok_or_else(|| Error::file(path, "no 'Method | condition | ...' header row"))?,
        methods,
    };
    lb.check().map_err(|e| Error::file(path, e.to_string()))?;
    Ok(lb)
}

/// Rows of a published table that give the thresholds, not a method.
fn is_threshold_row(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    ["distance", "orient", "threshold"]
        .iter()
        .any(|k| n.starts_with(k))
}

/// Reads [`parse_leaderboard_markdown`] from a file.
pub fn read_leaderboard_markdown(path: &Path) -> Result<Leaderboard> {
    parse_leaderboard_markdown(path, &read_text(path)?)
}

impl Leaderboard {
    fn check(&self) -> Result<()> {
        if self.methods.is_empty() {
            return Err(Error::invalid("empty leaderboard"));
        }
        let shape: Vec<usize> = self.methods[0].values.iter().map(Vec::len).collect();
        for m in &self.methods {
            let s: Vec<usize> = m.values.iter().map(Vec::len).collect();
            if s != shape || s.len() != self.conditions.len() {
                return Err(Error::invalid(format!(
                    "method '{}' has a different shape",
                    m.name
                )));
            }
        }
        Ok(())
    }
}

fn cells(m: &MethodRow) -> Vec<f64> {
    m.values.iter().flatten().copied().collect()
}

/// Copeland scores (wins - losses).
pub fn copeland(lb: &Leaderboard) -> Vec<f64> {
    let c: Vec<Vec<f64>> = lb.methods.iter().map(cells).collect();
    (0..c.len())
        .map(|a| {
            (0..c.len())
                .filter(|&b| b != a)
                .map(|b| {
                    let wa = c[a].iter().zip(&c[b]).filter(|(x, y)| x > y).count();
                    let wb = c[a].iter().zip(&c[b]).filter(|(x, y)| x < y).count();
                    match wa.cmp(&wb) {
                        std::cmp::Ordering::Greater => 1.0,
                        std::cmp::Ordering::Less => -1.0,
                        std::cmp::Ordering::Equal => 0.0,
                    }
                })
                .sum()
        })
        .collect()
}

/// Borda scores (sum over cells of `n - rank`, ties share the mean rank).
#[allow(clippy::needless_range_loop)] // cell-major indexing reads clearer here
pub fn borda(lb: &Leaderboard) -> Vec<f64> {
    let c: Vec<Vec<f64>> = lb.methods.iter().map(cells).collect();
    let n = c.len();
    let ncell = c.first().map_or(0, Vec::len);
    let mut score = vec![0.0; n];
    for k in 0..ncell {
        for a in 0..n {
            let better = (0..n).filter(|&b| c[b][k] > c[a][k]).count();
            let equal = (0..n).filter(|&b| c[b][k] == c[a][k]).count();
            let rank = better as f64 + (equal as f64 + 1.0) / 2.0;
            score[a] += n as f64 - rank;
        }
    }
    score
}

fn pstd(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

/// (ICB, CCB) of a method (smaller = more balanced).
pub fn balance(m: &MethodRow) -> (f64, f64) {
    let icb = m.values.iter().map(|v| pstd(v)).sum::<f64>() / m.values.len().max(1) as f64;
    let means: Vec<f64> = m
        .values
        .iter()
        .map(|v| v.iter().sum::<f64>() / v.len().max(1) as f64)
        .collect();
    (icb, pstd(&means))
}

/// Methods sharing a rank.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RankGroup {
    /// 1-based rank (competition ranking: 1, 2, 2, 4).
    pub rank: usize,
    /// Methods at this rank, in leaderboard order.
    pub methods: Vec<String>,
}

/// Base and tie-broken rankings of one scoring method.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Ranking {
    /// "copeland" or "borda".
    pub method: String,
    /// Scores, in leaderboard order.
    pub scores: Vec<f64>,
    /// Ranking by score alone.
    pub base: Vec<RankGroup>,
    /// Ranking with the balance tie-break.
    pub balanced: Vec<RankGroup>,
}

fn group(lb: &Leaderboard, keys: &[(f64, f64, f64)], use_balance: bool) -> Vec<RankGroup> {
    let mut idx: Vec<usize> = (0..keys.len()).collect();
    let key = |i: usize| {
        let k = keys[i];
        if use_balance {
            (-k.0, k.1, k.2)
        } else {
            (-k.0, 0.0, 0.0)
        }
    };
    idx.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.total_cmp(&kb.0)
            .then(ka.1.total_cmp(&kb.1))
            .then(ka.2.total_cmp(&kb.2))
            .then(a.cmp(&b))
    });
    let mut out: Vec<RankGroup> = Vec::new();
    let mut prev = None;
    for (pos, &i) in idx.iter().enumerate() {
        let k = key(i);
        let name = lb.methods[i].name.clone();
        match (prev, out.last_mut()) {
            (Some(p), Some(g)) if p == k => g.methods.push(name),
            _ => out.push(RankGroup {
                rank: pos + 1,
                methods: vec![name],
            }),
        }
        prev = Some(k);
    }
    out
}

/// Copeland and Borda rankings, each with and without the balance tie-break.
pub fn rank(lb: &Leaderboard) -> Result<Vec<Ranking>> {
    lb.check()?;
    let bal: Vec<(f64, f64)> = lb.methods.iter().map(balance).collect();
    Ok([("copeland", copeland(lb)), ("borda", borda(lb))]
        .into_iter()
        .map(|(name, scores)| {
            let keys: Vec<(f64, f64, f64)> = scores
                .iter()
                .zip(&bal)
                .map(|(s, b)| (*s, b.0, b.1))
                .collect();
            Ranking {
                method: name.to_string(),
                base: group(lb, &keys, false),
                balanced: group(lb, &keys, true),
                scores,
            }
        })
        .collect())
}

/// Markdown: one line per rank group, base and balanced side by side.
pub fn ranking_markdown(r: &Ranking) -> String {
    let fmt = |g: &[RankGroup]| -> Vec<String> {
        g.iter()
            .map(|x| format!("{}: {}", x.rank, x.methods.join(", ")))
            .collect()
    };
    let (a, b) = (fmt(&r.base), fmt(&r.balanced));
    let mut s = format!(
        "| {} base | {} + balance (ICB, then CCB) |\n|---|---|\n",
        r.method, r.method
    );
    for i in 0..a.len().max(b.len()) {
        s.push_str(&format!(
            "| {} | {} |\n",
            a.get(i).map_or("", String::as_str),
            b.get(i).map_or("", String::as_str)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lb(rows: &[(&str, [f64; 6])]) -> Leaderboard {
        Leaderboard {
            conditions: vec!["day".into(), "night".into()],
            methods: rows
                .iter()
                .map(|(n, v)| MethodRow {
                    name: n.to_string(),
                    values: vec![v[..3].to_vec(), v[3..].to_vec()],
                })
                .collect(),
        }
    }

    #[test]
    fn copeland_borda_and_ties() {
        let l = lb(&[
            ("A", [90.0, 95.0, 99.0, 50.0, 60.0, 70.0]),
            ("B", [80.0, 90.0, 95.0, 40.0, 50.0, 60.0]),
            ("C", [80.0, 90.0, 95.0, 40.0, 50.0, 60.0]),
            ("D", [85.0, 85.0, 85.0, 45.0, 45.0, 45.0]),
        ]);
        let c = copeland(&l);
        // A beats everyone; B = C tie each other; B, C vs D: B higher in 4 of 6 cells.
        assert_eq!(c, vec![3.0, 0.0, 0.0, -3.0]);
        let b = borda(&l);
        // Cell 1: A 90 rank1 -> 3, D 85 -> 2, B/C 80 share rank 3.5 -> 0.5.
        assert!((b[0] - 18.0).abs() < 1e-12);
        let r = rank(&l).unwrap();
        assert_eq!(
            r[0].base[1],
            RankGroup {
                rank: 2,
                methods: vec!["B".into(), "C".into()]
            }
        );
        // identical numbers stay tied after the balance tie-break
        assert_eq!(
            r[0].balanced[1].methods,
            vec!["B".to_string(), "C".to_string()]
        );
        let md = ranking_markdown(&r[0]);
        assert!(md.contains("2: B, C"));
    }

    #[test]
    fn balance_breaks_score_ties() {
        // Same Copeland score (they tie pairwise 3-3), E more balanced.
        let l = lb(&[
            ("E", [80.0, 80.0, 80.0, 60.0, 60.0, 60.0]),
            ("F", [90.0, 90.0, 90.0, 50.0, 50.0, 50.0]),
        ]);
        let r = rank(&l).unwrap();
        assert_eq!(r[0].base.len(), 1);
        // ICB both 0; CCB: E 10, F 20 -> E first.
        assert_eq!(r[0].balanced[0].methods, vec!["E".to_string()]);
        assert_eq!(r[0].balanced[1].rank, 2);
    }

    const SEED_TABLE_HEAD: &str = "Method | Day | Night |\n---|---|---|\ndistance [m] | 0.25/0.50/5.0 | 0.25/0.50/5.0 |\norient. [deg] | 2/5/10 | 2/5/10 |\n";

    #[test]
    fn markdown_tables_parse_like_published() {
        let text = format!(
            "intro line\n\n{SEED_TABLE_HEAD}A | 90.9/96.7/99.5 | 78.5/91.1/98.4 |\nB | 0.0/0.0/0.0 | 71.2/86.9/97.9 |\n\nRank | Method |\n"
        );
        let lb = parse_leaderboard_markdown(Path::new("t.md"), &text).unwrap();
        assert_eq!(lb.conditions, vec!["Day", "Night"]);
        assert_eq!(lb.methods.len(), 2);
        assert_eq!(
            lb.methods[1].values,
            vec![vec![0.0, 0.0, 0.0], vec![71.2, 86.9, 97.9]]
        );
        let bad = format!("{SEED_TABLE_HEAD}A | 1/2/3 | 4/5/6 |\nA | 1/2/3 | 4/5/6 |\n");
        let e = parse_leaderboard_markdown(Path::new("t.md"), &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.md:6") && e.contains("duplicate"), "{e}");
        let ragged = format!("{SEED_TABLE_HEAD}A | 1/2/3 | 4/5/6 |\nB | 1/2 | 4/5/6 |\n");
        let e = parse_leaderboard_markdown(Path::new("t.md"), &ragged)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.md") && e.contains("shape"), "{e}");
        let e = parse_leaderboard_markdown(Path::new("t.md"), "A | 1 |\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("header"), "{e}");
    }

    /// Seed 004's 15-method day/night table (read from `../shared/seeds`
    /// when present): identical rows stay tied in every ranking, and the
    /// balance tie-break orders Method 4 before Method 3, as the seed's
    /// improved ranking does. docs/METRICS.md compares the rest.
    #[test]
    fn seed_fifteen_method_table() {
        let seed = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/seeds/004_921b765fbeffcce0.txt");
        let Ok(text) = std::fs::read_to_string(&seed) else {
            eprintln!("skipped: {} not found", seed.display());
            return;
        };
        let start = text.find("Method | Day | Night |").unwrap();
        let lb = parse_leaderboard_markdown(&seed, &text[start..]).unwrap();
        assert_eq!(lb.methods.len(), 15);
        let rankings = rank(&lb).unwrap();
        let group_of = |g: &[RankGroup], m: &str| {
            g.iter()
                .position(|x| x.methods.iter().any(|n| n == m))
                .unwrap()
        };
        for r in &rankings {
            for g in [&r.base, &r.balanced] {
                assert_eq!(
                    group_of(g, "Method 10"),
                    group_of(g, "Method 11"),
                    "{}",
                    r.method
                );
                assert_eq!(g[0].methods, vec!["Method 1"], "{}", r.method);
            }
        }
        let cop = &rankings[0];
        assert_eq!(cop.method, "copeland");
        assert_eq!(
            group_of(&cop.base, "Method 3"),
            group_of(&cop.base, "Method 4")
        );
        assert!(group_of(&cop.balanced, "Method 4") < group_of(&cop.balanced, "Method 3"));
    }

    #[test]
    fn csv_errors_name_line() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("lb.csv");
        std::fs::write(
            &p,
            "method,condition,a,b,c\nM1,day,1,2,3\nM1,night,1,2,3\nM2,day,1,2,3\nM2,dusk,1,2,3\n",
        )
        .unwrap();
        let e = read_leaderboard_csv(&p).unwrap_err().to_string();
        assert!(e.contains("lb.csv:5"), "{e}");
        std::fs::write(
            &p,
            "M1,day,1,2,3\nM1,night,1,2,3\nM2,day,1,2,3\nM2,night,1,2,x\n",
        )
        .unwrap();
        assert!(
            read_leaderboard_csv(&p)
                .unwrap_err()
                .to_string()
                .contains("lb.csv:4")
        );
        std::fs::write(
            &p,
            "M1,day,1,2,3\nM1,night,1,2,3\nM2,day,3,2,3\nM2,night,1,2,3\n",
        )
        .unwrap();
        let l = read_leaderboard_csv(&p).unwrap();
        assert_eq!(l.conditions, vec!["day", "night"]);
        assert_eq!(rank(&l).unwrap()[0].base[0].methods, vec!["M2".to_string()]);
    }
}
