//! `skyloc embed`: global descriptors of images with an EffiVGG model, as
//! an `.npy` matrix (N x D, f32) plus a name list (one file name per line,
//! row order), the inputs of `skyloc eval retrieval`.

use std::path::{Path, PathBuf};

use clap::Args;
use skyloc_features::data::{ImageStack, load_stack};
use skyloc_features::train::{DEFAULT_SIZE, embed_stack};
use skyloc_nn::infer::Model;

use crate::BadInput;

/// Arguments of `skyloc embed`.
#[derive(Debug, Args)]
pub struct EmbedArgs {
    /// Images (PNG, JPEG, TIFF) or folders of images.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output `.npy`; the names go to the same path with `.txt`.
    #[arg(short, long)]
    pub out: PathBuf,
    /// EffiVGG ONNX model (e.g. a run's effivgg.onnx; default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Input side, pixels (shorter side resized, centre crop; default: the
    /// shipped model's training size, or 128 with --model).
    #[arg(long)]
    pub size: Option<usize>,
    /// Inference backend: tract or onnxruntime.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Inference threads (0 = engine default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// The retrieval EffiVGG of a command: a `skyloc train features` run's
/// deploy model (`--features-run DIR`) or the shipped one.
pub struct RetrievalModel {
    /// The loaded model.
    pub model: Model,
    /// Its input side, pixels (the run's `config.json`).
    pub size: usize,
    /// Its ONNX bytes (rendered-view databases record their digest).
    pub bytes: std::borrow::Cow<'static, [u8]>,
    /// What the reports call it.
    pub label: &'static str,
}

/// Loads `run`'s deploy model, or the shipped one when `None`.
pub fn retrieval_model(
    run: Option<&Path>,
    opts: &skyloc_nn::infer::InferOptions,
) -> anyhow::Result<RetrievalModel> {
    Ok(match run {
        Some(dir) => {
            let (model, size, bytes) = skyloc_features::train::load_run_model_bytes(dir, opts)?;
            RetrievalModel {
                model,
                size,
                bytes: bytes.into(),
                label: "EffiVGG (--features-run, fused)",
            }
        }
        None => RetrievalModel {
            model: skyloc_features::builtin::model(opts)?,
            size: skyloc_features::builtin::input_size()?,
            bytes: skyloc_features::builtin::MODEL.into(),
            label: "EffiVGG (shipped, fused)",
        },
    })
}

fn images(inputs: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        out.extend(crate::enhance::images_in(input)?);
    }
    Ok(out)
}

fn names_path(out: &Path) -> PathBuf {
    out.with_extension("txt")
}

/// Runs `skyloc embed`.
pub fn run(args: EmbedArgs) -> anyhow::Result<()> {
    let opts = crate::enhance::infer_options(&args.backend, args.threads)?;
    let (model, name, size) = match &args.model {
        Some(p) => (
            Model::load(p, &opts)?,
            p.display().to_string(),
            args.size.unwrap_or(DEFAULT_SIZE),
        ),
        None => (
            skyloc_features::builtin::model(&opts)?,
            skyloc_features::builtin::NAME.to_owned(),
            args.size.unwrap_or(skyloc_features::builtin::input_size()?),
        ),
    };
    let c = model.contract();
    if c.task != skyloc_features::model::TASK {
        return Err(BadInput(format!(
            "{name}: a '{}' model, not an embedding model",
            c.task
        ))
        .into());
    }
    let norm = c
        .input_normalisation()
        .cloned()
        .ok_or_else(|| BadInput(format!("{name}: the contract has no input normalisation")))?;
    let files = images(&args.inputs)?;
    let stack: ImageStack = load_stack(&files, size, &norm)?;
    let (desc, dim) = embed_stack(&model, &stack)?;
    let mut names = String::new();
    for f in &files {
        names.push_str(
            &f.file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default(),
        );
        names.push('\n');
    }
    skyloc_metrics::retrieval::io::write_npy_f32(&args.out, files.len(), dim, &desc)?;
    let np = names_path(&args.out);
    skyloc_core::fsutil::write_bytes_atomic(&np, names.as_bytes())?;
    eprintln!(
        "{} images -> {} ({} x {dim}), names in {}",
        files.len(),
        args.out.display(),
        files.len(),
        np.display()
    );
    Ok(())
}
