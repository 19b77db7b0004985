//! `alam export-weights`: ONNX and safetensors of a run's policies, with policy.json.

use std::path::PathBuf;
use std::sync::Arc;

use alam_robot::RobotModel;

use alam_train::RunDir;
use alam_train::export::{Formats, export_run};
use clap::{Args, ValueEnum};

/// Export formats.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Format {
    /// ONNX graphs (opset 17).
    Onnx,
    /// safetensors weights.
    Safetensors,
    /// Both.
    All,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A finished training run.
    #[arg(long, value_name = "DIR")]
    run: PathBuf,
    /// What to write.
    #[arg(long, value_enum, default_value = "all")]
    format: Format,
    /// Where (default: RUN/export).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

pub fn run(a: ExportArgs, model: RobotModel) -> anyhow::Result<()> {
    let run = RunDir::new(a.run.clone());
    anyhow::ensure!(run.exists(), "--run {}: not a run folder (no config.toml)", a.run.display());
    let out = a.out.unwrap_or_else(|| a.run.join("export"));
    let formats = match a.format {
        Format::Onnx => Formats { onnx: true, safetensors: false },
        Format::Safetensors => Formats { onnx: false, safetensors: true },
        Format::All => Formats { onnx: true, safetensors: true },
    };
    for path in export_run(&run, &Arc::new(model), &out, formats)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}
