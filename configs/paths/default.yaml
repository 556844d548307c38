# Where a run writes: checkpoints, logs, summaries. Defaults to Hydra's run directory (= out=).
output_dir: ${hydra:runtime.output_dir}
