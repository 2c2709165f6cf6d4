//! `example_play BAG [RATE]`: node_kit::play::play_bag for tests and the benches (the user
//! facing command is `calib play`).
fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let bag = args.next().ok_or_else(|| anyhow::anyhow!("usage: example_play BAG [RATE]"))?;
    let rate: f64 = args.next().map(|r| r.parse()).transpose()?.unwrap_or(1.0);
    let _ = env_logger::Builder::from_env(
        env_logger::Env::default().default_filter_or("info,rustdds=error,ros2_client=error"),
    )
    .try_init();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let opts = node_kit::play::PlayOptions { rate, ..Default::default() };
    let stats = rt.block_on(node_kit::play::play_bag(std::path::Path::new(&bag), opts))?;
    println!("PLAYED {:?} skipped={} wall={:.2}s", stats.published, stats.skipped, stats.wall.as_secs_f64());
    Ok(())
}
