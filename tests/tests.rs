//! The integration tests, one binary with a module per area (`cargo test --test integration
//! velodyne::` runs one area). Shared helpers live in `common`. The counting-allocator test
//! is its own binary (tests/recording_memory.rs): a global allocator here would count the
//! allocations of every test running beside it.

mod common;

mod classify_sim;
mod cli;
mod decode_real;
mod drive_files;
mod eval_grids;
mod fuzz_regressions;
mod gnss_faults;
mod ground_kitti;
mod ground_sim;
mod label_run;
mod mapper_sim;
mod motion_sim;
mod nn_fixture;
mod pipeline_lib;
mod python_loader;
mod roadmap_sim;
mod runspeed;
mod train_net;

mod dataset {
    mod concurrent;
    mod fleet;
    mod foxglove;
    mod full_disk;
    mod pcd;
    mod shard;
    mod writers;
}

mod map {
    mod cli;
    mod formats;
    mod geometry;
    mod opendrive;
    mod real;
    mod repair;
}

mod recording {
    mod damaged;
    mod real;
    mod roundtrip;
}

mod sim {
    mod cli;
    mod decode;
    mod drive;
    mod physics;
    mod towns;
}

mod velodyne {
    mod decode_oracles;
    mod nebula;
    mod proptests;
    mod range_image;
    mod real;
    mod synthetic;
    mod two_point;
}
