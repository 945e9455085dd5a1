//! `skyloc retrieve`: the top-K gallery tiles of every query, from the
//! descriptor files of `skyloc embed`. Writes a ranked-list file (one line
//! per query: `query g1 g2 ...`, best first), the `--ranked` input of
//! `skyloc eval retrieval`, and prints the top hits.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use skyloc_features::retrieve::top_k;
use skyloc_metrics::retrieval::io::{read_names, read_npy};
use skyloc_nn::Tensor;

use crate::BadInput;

/// Arguments of `skyloc retrieve`.
#[derive(Debug, Args)]
pub struct RetrieveArgs {
    /// Query descriptors (`.npy`, N x D; names in the `.txt` beside it).
    pub queries: PathBuf,
    /// Gallery descriptors (`.npy`, G x D; names in the `.txt` beside it).
    pub gallery: PathBuf,
    /// Tiles kept per query.
    #[arg(short, long, default_value_t = 10)]
    pub k: usize,
    /// Output ranked-list file.
    #[arg(short, long)]
    pub out: PathBuf,
}

fn load(npy: &Path) -> anyhow::Result<(Tensor, Vec<String>)> {
    let m = read_npy(npy)?;
    let names_path = npy.with_extension("txt");
    let names = read_names(&names_path)?;
    if names.len() != m.rows {
        return Err(BadInput(format!(
            "{}: {} descriptors but {} names in {}",
            npy.display(),
            m.rows,
            names.len(),
            names_path.display()
        ))
        .into());
    }
    let t = Tensor::new(vec![m.rows, m.cols], m.data)?;
    Ok((t, names))
}

/// Runs `skyloc retrieve`.
pub fn run(args: RetrieveArgs) -> anyhow::Result<()> {
    let (q, qn) = load(&args.queries)?;
    let (g, gn) = load(&args.gallery)?;
    let hits = top_k(&q, &g, args.k).map_err(|e| {
        BadInput(format!(
            "{} vs {}: {e}",
            args.queries.display(),
            args.gallery.display()
        ))
    })?;
    let mut text = String::new();
    for (name, h) in qn.iter().zip(&hits) {
        text.push_str(name);
        for x in h {
            let _ = write!(text, " {}", gn[x.index]);
        }
        text.push('\n');
    }
    skyloc_core::fsutil::write_bytes_atomic(&args.out, text.as_bytes())?;
    for (name, h) in qn.iter().zip(&hits).take(5) {
        if let Some(best) = h.first() {
            eprintln!("{name}: {} ({:.3})", gn[best.index], best.score);
        }
    }
    eprintln!(
        "{} queries x {} tiles -> {} (top {})",
        qn.len(),
        gn.len(),
        args.out.display(),
        args.k.min(gn.len())
    );
    Ok(())
}
