//! `calib`: the arbicalib command-line tool.
fn main() {}
