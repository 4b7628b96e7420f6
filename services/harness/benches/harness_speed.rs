//! Speed of the in-process harness: one whole 10 s teleoperation demonstration at 30 degrees
//! (10 000 ticks of simulator + controller, contact included). The real-time factor is 10 s
//! divided by the time per iteration. Run pinned to one core:
//! `taskset -c 1 cargo bench -p bilateral-harness --bench harness_speed`.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use shared::Config;

fn one_demonstration(c: &mut Criterion) {
    let mut config = Config::default();
    config.simulator.world.ruler_angle_deg = 30.0;
    let mut group = c.benchmark_group("harness");
    group.sample_size(20);
    group.bench_function("teleop_10s_virtual", |b| {
        b.iter(|| harness::run(&config, 1, 10.0, |_| {}))
    });
    group.finish();
}

criterion_group!(benches, one_demonstration);
criterion_main!(benches);
