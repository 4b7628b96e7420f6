//! Speed of the in-process harness: one second of virtual teleoperation (1000 ticks of
//! simulator + controller). The real-time factor is 1 s divided by the time per iteration.

use criterion::{criterion_group, criterion_main, Criterion};
use shared::Config;

fn one_virtual_second(c: &mut Criterion) {
    let config = Config::default();
    let mut group = c.benchmark_group("harness");
    group.sample_size(20);
    group.bench_function("teleop_1s_virtual", |b| {
        b.iter(|| harness::run(&config, 1, 1.0, |_| {}))
    });
    group.finish();
}

criterion_group!(benches, one_virtual_second);
criterion_main!(benches);
