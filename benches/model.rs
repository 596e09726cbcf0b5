//! Cost of the closed-form dynamics f(x, u) and of one RK4 step of the plant.
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use slung::model::{self, idx, Params};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let p = Params::default();
    let mut x = model::hover_state(Vector3::new(0.5, -0.2, -1.5));
    x[idx::U] = 0.4;
    x[idx::THETA] = 0.1;
    x[idx::XL] += 0.2;
    x[idx::UL] = 0.3;
    let u = model::hover_input(&p);
    c.bench_function("f(x,u)", |b| {
        b.iter(|| model::f(black_box(&p), black_box(&x), black_box(&u)))
    });
    c.bench_function("rk4 step 2.5 ms", |b| {
        b.iter(|| model::rk4(black_box(&p), black_box(&x), black_box(&u), 1.0 / 400.0))
    });
    c.bench_function("jacobian (dual numbers)", |b| {
        b.iter(|| model::jacobian(black_box(&p), black_box(&x), black_box(&u)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
