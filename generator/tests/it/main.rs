//! The generator's integration tests, as one binary.
//!
//! One binary links once instead of thirteen times, and its tests share one pool of
//! threads: the long ones (the memorisation run, label statistics, Blender renders) run
//! beside each other instead of each binary waiting for its slowest test in turn.

mod assets;
mod dataset;
mod download;
mod hand_files;
mod joint_maps;
mod labels;
mod model_cli;
mod poses;
mod python_reader;
mod refine_cli;
mod refine_real_hand;
mod render_blender;
mod render_cli;
mod rigs_cli;
mod slurm_array;
