//! One step of each filter (predict + corrections + attitude output) on the paper's simulation
//! 2 at 100 Hz, one criterion group per filter by its configuration name (`keel/step`,
//! `paper/step`, …). The paper quotes under 100 µs a step on a PC; the target here is under
//! 1 µs.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use fuser::filter::{FilterConfig, FilterKind};
use std::hint::black_box;
use synthetic::{Synthetic, SyntheticConfig};

fn filter_step(c: &mut Criterion) {
    let cfg = SyntheticConfig {
        duration_s: 10.0,
        realtime: false,
        ..Default::default()
    };
    let samples: Vec<_> = Synthetic::new(&cfg).expect("synthetic").collect();
    for kind in FilterKind::ALL {
        let filter = FilterConfig {
            filter: kind,
            ..FilterConfig::default()
        };
        let mut group = c.benchmark_group(kind.name());
        group.bench_function("step", |b| {
            b.iter_batched_ref(
                || (filter.build().expect("filter"), 0usize),
                |(f, i)| {
                    let s = &samples[*i % samples.len()];
                    *i += 1;
                    black_box(f.step(black_box(s)))
                },
                BatchSize::NumIterations(1000),
            )
        });
        group.bench_function("1000 samples offline", |b| {
            b.iter_batched_ref(
                || filter.build().expect("filter"),
                |f| {
                    for s in &samples[..1000] {
                        black_box(f.step(black_box(s)));
                    }
                },
                BatchSize::SmallInput,
            )
        });
        group.finish();
    }
}

criterion_group!(benches, filter_step);
criterion_main!(benches);
