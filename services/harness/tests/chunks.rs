//! A chunked policy's chunks in virtual time, through the controller as the arms would get
//! them: overlapping chunks become one master command per tick with no step beyond what
//! interpolation between policy steps gives (where a chunk starts or stops counting, or
//! between), the arm follows the blended reference, and once the last chunk expires control
//! holds, flagging the policy stale.

use control::chunk_blend::{Chunk, MAX_STEPS};
use device::sim::{start_pose, Driver};
use harness::Harness;
use shared::frames::{control_flags, ControlMode};
use shared::Config;

const STEP: u64 = 10;
const MS: u64 = 1_000_000;

/// A chunk made at tick `made` for the 10 ticks after it: joint 0's master angle ramping from
/// `from` by `slope` rad a tick, off by `offset` (each chunk's own disagreement), every other
/// value the start pose's; expiring 60 ms after it was made.
fn chunk(made: u64, start: [f64; 3], from: f64, slope: f64, offset: f64) -> Chunk {
    let mut values = [[0.0; 9]; MAX_STEPS];
    let first = made + STEP;
    for (i, v) in values.iter_mut().take(10).enumerate() {
        let tick = first + i as u64 * STEP;
        v[..3].copy_from_slice(&start);
        v[0] = from + slope * tick as f64 + offset;
    }
    Chunk {
        header: shared::frames::FrameHeader::new(made / STEP, made * MS),
        first_tick: first,
        step_ticks: STEP,
        len: 10,
        values,
        expiry_ns: (made + 60) * MS,
        ..Chunk::default()
    }
}

#[test]
fn blended_chunks_move_the_arm_without_a_step_and_an_expired_chunk_falls_back_to_hold() {
    let config = Config::default();
    let start = start_pose(&config.simulator, &config.operator, 1000);
    let mut h = Harness::new(
        &config,
        Driver::Nobody { start },
        ControlMode::AutonomousModel2,
    );
    // Chunks every 10 ticks for 1.5 s, each off the common ramp by up to ±0.01 rad.
    let (slope, last_chunk) = (2e-5, 1500u64);
    let mut state = 7u64;
    let mut offset = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
    };
    let (mut previous, mut largest_at_arrival, mut largest_between) = (None::<f64>, 0.0f64, 0.0f64);
    let mut stale_from = None;
    let mut last_angle = 0.0;
    let mut offsets = Vec::new();
    for tick in 0..2000u64 {
        if tick % STEP == 0 && tick <= last_chunk {
            let o = offset();
            offsets.push(o);
            h.offer_chunk(chunk(tick, start, start[0], slope, o))
                .unwrap();
        }
        // A chunk begins to count 10 ticks after it is made (at a multiple of 10) and stops
        // after its expiry (one tick past a multiple of 10).
        let switch = tick % STEP <= 1;
        let (t, used) = h.step_with_policies();
        if let Some(c) = used {
            let v = c.values[0];
            if let Some(p) = previous.filter(|_| tick >= 100) {
                let d = (v - p).abs();
                if switch {
                    largest_at_arrival = largest_at_arrival.max(d);
                } else {
                    largest_between = largest_between.max(d);
                }
            }
            previous = Some(v);
        }
        if tick >= 100 && t.state.flags & control_flags::POLICY_STALE != 0 && stale_from.is_none() {
            stale_from = Some(tick);
        }
        if tick == last_chunk {
            last_angle = t.state.slave.angle[0];
        }
    }
    // Put in charge at once, each chunk would step the reference by its disagreement with the
    // last; blended, each chunk fading in over its first policy step and out over its last,
    // no tick moves it more than interpolating across that disagreement over one policy step
    // (10 ticks) would, plus the ramp.
    let alone = offsets
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0f64, f64::max);
    println!(
        "reference change per tick: at a chunk's start or end {largest_at_arrival:.2e} rad, between {largest_between:.2e} rad; each chunk alone would step {alone:.2e} rad"
    );
    assert!(
        alone > 0.015,
        "the chunks disagree by {alone} at most: no test"
    );
    let interpolation = alone / STEP as f64 + slope;
    assert!(
        largest_at_arrival.max(largest_between) <= interpolation,
        "the reference stepped by {largest_at_arrival} rad where a chunk starts or ends and \
         {largest_between} rad between, more than interpolation's {interpolation} rad (alone: {alone})"
    );
    assert!(largest_between > 0.0, "the reference moved");
    // The arm followed the ramp (1.5 s at 2e-5 rad a tick: 0.03 rad).
    let moved = last_angle - start[0];
    assert!(
        (0.015..0.05).contains(&moved),
        "the slave's joint 0 moved {moved} rad along a 0.03 rad ramp"
    );
    // The last chunk was made at tick 1500 and expires 60 ms later: stale from there.
    let stale_from = stale_from.expect("control never flagged the policy stale");
    assert!(
        (1500..=1562).contains(&stale_from),
        "stale from tick {stale_from}"
    );
}
