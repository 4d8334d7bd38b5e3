//! End-to-end: `ccrl-cli bench --training` on the tiny experiment writes its
//! tables and its rounds, with a product count that matches the networks'
//! shapes, and refuses what it cannot time.

mod common;

use common::{bin, temp_dir, TINY};

/// Floating-point operations of one tiny iteration's actor products:
/// forward, weight gradient and input gradient (three products per layer)
/// for every trajectory and step.
fn tiny_actor_flops() -> f64 {
    let (trajectories, horizon) = (256.0, 20.0);
    // 3 -> 16 -> 16 -> 1: multiply-adds per sample.
    let macs = 3.0 * 16.0 + 16.0 * 16.0 + 16.0;
    3.0 * 2.0 * macs * trajectories * horizon
}

#[test]
fn times_iterations_and_counts_their_products() {
    let dir = temp_dir("bench-training");
    let exp = dir.join("tiny.ron");
    std::fs::write(&exp, TINY).unwrap();
    let out = dir.join("out");
    let status = bin()
        .args(["bench", "--training", "--iterations", "2", "--warmup", "0", "--threads", "1,2", "--out"])
        .arg(&out)
        .arg(&exp)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let csv = std::fs::read_to_string(out.join("training_time.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4, "f32 and f64 on 1 and 2 threads:\n{csv}");
    for row in &rows {
        let num = |i: usize| row[i].parse::<f64>().unwrap();
        let (median, flops, floor) = (num(2), num(3), num(4));
        // On all units, the critic's products come on top of the actor's,
        // and are far fewer: the count must lie between the actor's and
        // twice it. The products run leave out the units a batch keeps at
        // zero, so they are at most that.
        let actor = tiny_actor_flops();
        let (uncut, uncut_floor, uncut_multiple) = (num(18), num(19), num(20));
        assert!(uncut > actor && uncut < 2.0 * actor, "{uncut} against the actor's {actor}");
        assert!(flops > 0.0 && flops <= uncut, "{flops} run against {uncut} on all units");
        assert!(uncut_floor > 0.0 && uncut_multiple > 0.0, "{row:?}");
        assert!(median > 0.0 && floor > 0.0, "{row:?}");
        // The stored workspaces hold at least the actor's hidden layers of
        // every trajectory and step, and their trip takes time.
        let (bytes, trip) = (num(13), num(14));
        assert!(bytes > 256.0 * 20.0 * 16.0 * 4.0 && trip > 0.0, "{row:?}");
        // The products and the element-wise passes are disjoint parts of
        // the networks' passes (actor and critic): each is a real share,
        // and together they fit inside the passes, up to the timers' grain.
        let (products, elementwise, actor, critic) = (num(6), num(7), num(8), num(9));
        assert!(elementwise > 0.0 && products > 0.0, "{row:?}");
        assert!(products + elementwise <= actor + critic + 0.02, "{row:?}");
        // The floor with the threads together is a real time; on one
        // thread it is the floor itself.
        let together = num(16);
        assert!(together > 0.0 && num(17) > 0.0, "{row:?}");
        if row[1] == "1" {
            assert_eq!(together, floor, "{row:?}");
        }
    }
    // Every timed round of every variant, with positive times.
    let rounds = std::fs::read_to_string(out.join("training_rounds.csv")).unwrap();
    let rounds: Vec<Vec<&str>> = rounds.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rounds.len(), 2 * 4, "{rounds:?}");
    let positive = |r: &[&str], i: usize| r[i].parse::<f64>().unwrap() > 0.0;
    assert!(rounds.iter().all(|r| r.len() == 8 && positive(r, 3) && positive(r, 5) && positive(r, 7)), "{rounds:?}");
    let md = std::fs::read_to_string(out.join("training_time.md")).unwrap();
    assert!(md.contains("| f32 | 2 |"), "{md}");
    assert!(md.contains("Steal time") && md.contains("The trip to memory"), "{md}");
    assert!(
        md.contains("The floor with the threads together") && md.contains("timed on both threads together"),
        "{md}"
    );
    // The one-thread iterations' products by shape: the tiny actor's
    // hidden layer forward (a 64-row chunk times 16 x 16) is among them.
    assert!(md.contains("by shape") && md.contains("| 64 x 16 x 16 | "), "{md}");
}

#[test]
fn refuses_online_methods_and_bad_options() {
    let dir = temp_dir("bench-training-bad");
    let exp = dir.join("tiny.ron");
    std::fs::write(&exp, TINY).unwrap();
    let zero = bin().args(["bench", "--training", "--threads", "0"]).arg(&exp).output().unwrap();
    assert_eq!(zero.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--threads"));
    let smpc = dir.join("smpc.ron");
    std::fs::write(&smpc, std::fs::read_to_string("../experiments/car_following_smpc_90.ron").unwrap()).unwrap();
    let online = bin().args(["bench", "--training"]).arg(&smpc).output().unwrap();
    assert_eq!(online.status.code(), Some(2));
    let err = String::from_utf8_lossy(&online.stderr);
    assert!(err.contains("algorithm") && err.contains("SMPC"), "{err}");
}
