//! `skyloc enhance`: low-light enhancement of images or folders, and the
//! held-out evaluation (`--evaluate`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use skyloc_enhance::enhance::{BackendKind, EnhanceParams, Enhancer, InferOptions};
use skyloc_enhance::frame::{read_image, write_image};

use crate::BadInput;

/// Arguments of `skyloc enhance`.
#[derive(Debug, Args)]
pub struct EnhanceArgs {
    /// Input image (PNG, JPEG, TIFF; 8/16-bit grey or RGB) or folder of images.
    pub input: Option<PathBuf>,
    /// Output folder (created); files keep their names (JPEG input -> PNG).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Blend between input (0) and model output (1).
    #[arg(long, default_value_t = 1.0)]
    pub strength: f32,
    /// Mean luminance above which a frame passes through unchanged.
    #[arg(long, default_value_t = skyloc_enhance::enhance::DEFAULT_GATE_LUMINANCE)]
    pub gate: f32,
    /// Model file (default: the shipped model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Inference backend: tract or onnxruntime.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Inference threads (0 = engine default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Evaluate on the held-out synthetic scene and the darkened Brighton
    /// photos instead of enhancing (prints Markdown tables).
    #[arg(long)]
    pub evaluate: bool,
    /// Folder for the evaluation's rendered-frame cache.
    #[arg(long, default_value = "target/enhance-eval")]
    pub cache: PathBuf,
}

/// Inference options from `--backend` and `--threads` (shared by the
/// commands that run a model); an unknown backend is a [`BadInput`].
pub(crate) fn infer_options(backend: &str, threads: usize) -> anyhow::Result<InferOptions> {
    let backend: BackendKind = backend
        .parse()
        .map_err(|e| BadInput(format!("--backend {backend}: {e}")))?;
    Ok(InferOptions {
        backend,
        threads,
        ..InferOptions::default()
    })
}

/// `input` itself, or the PNG / JPEG / TIFF files of the folder `input`
/// (sorted); a missing path or an empty folder is a [`BadInput`].
pub(crate) fn images_in(input: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if !input.is_dir() {
        if !input.exists() {
            return Err(BadInput(format!("{}: no such file or folder", input.display())).into());
        }
        return Ok(vec![input.to_path_buf()]);
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(input)
        .with_context(|| input.display().to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let ext = skyloc_core::fsutil::extension_lower(p);
            matches!(ext.as_str(), "png" | "jpg" | "jpeg" | "tif" | "tiff")
        })
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(BadInput(format!("{}: no PNG, JPEG or TIFF images", input.display())).into());
    }
    Ok(v)
}

/// Runs `skyloc enhance`.
pub fn run(args: EnhanceArgs) -> anyhow::Result<()> {
    let opts = infer_options(&args.backend, args.threads)?;
    let params = EnhanceParams {
        strength: args.strength,
        gate_luminance: args.gate,
        ..EnhanceParams::default()
    };
    let enhancer = match &args.model {
        Some(p) => Enhancer::load(p, &opts, params),
        None => Enhancer::builtin(&opts, params),
    }?;
    if args.evaluate {
        let tables = skyloc_enhance::eval::evaluate_enhancer(&enhancer, &args.cache)?;
        for t in tables {
            println!("{}", t.markdown());
        }
        return Ok(());
    }
    let (Some(input), Some(out)) = (args.input, args.out) else {
        return Err(BadInput("give an input and -o OUT (or --evaluate)".into()).into());
    };
    let files = images_in(&input)?;
    std::fs::create_dir_all(&out).with_context(|| out.display().to_string())?;
    for f in &files {
        let (frame, depth) = read_image(f)?;
        let (res, rep) = enhancer
            .enhance(&frame)
            .with_context(|| f.display().to_string())?;
        let mut name = PathBuf::from(f.file_name().unwrap_or_default());
        let ext = skyloc_core::fsutil::extension_lower(f);
        if ext == "jpg" || ext == "jpeg" {
            name.set_extension("png");
        }
        let dst = out.join(name);
        write_image(&dst, &res, depth)?;
        eprintln!(
            "{} -> {}: {} (mean luminance {:.3} -> {:.3}, {:.0} ms)",
            f.display(),
            dst.display(),
            if rep.gated {
                "bright, unchanged"
            } else {
                "enhanced"
            },
            rep.mean_luminance_before,
            rep.mean_luminance_after,
            rep.ms
        );
    }
    Ok(())
}
