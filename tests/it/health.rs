//! The health checks of `autotelic-report` on training traces made to trip each rule: a tiny
//! run's trace, its epoch metrics copied to twelve epochs, one signal changed per trace.

use crate::helpers::{autotelic, report, tiny_train, write_trace, TempDir};
use autotelic::trace::{read_trace, EpochMetrics, Metric};

/// Sets metric `name` of `m` (adding it if absent).
fn set(m: &mut EpochMetrics, name: &str, v: f64) {
    match m.metrics.iter_mut().find(|x| x.name == name) {
        Some(x) => x.value = Some(v),
        None => m.metrics.push(Metric {
            name: name.into(),
            value: Some(v),
        }),
    }
}

#[test]
fn each_health_rule_fires_at_the_epoch_a_trace_trips_it() {
    let dir = TempDir::new("health_rules");
    let run = autotelic(dir.path(), &tiny_train("rn", "1", "1", "run"));
    assert_eq!(run.code, 0, "{}", run.stderr);
    let base = read_trace(&std::fs::read(dir.join("run/trace.mcap")).unwrap()).unwrap();
    let first = base.metrics[0].clone();
    // Twelve healthy epochs: losses flat, entropy and Q where a fresh run has them, success
    // well above a random policy's so that the run is not "stuck".
    let healthy = |e: u32| {
        let mut m = first.clone();
        m.epoch = e;
        m.global_success_rate = Some(0.5);
        set(&mut m, "critic_loss", 0.5);
        set(&mut m, "entropy", 2.0);
        set(&mut m, "q_max", 10.0);
        set(&mut m, "off_table_share", 0.0);
        set(&mut m, "lifted_share", 0.5);
        set(&mut m, "stacked_share", 0.5);
        m
    };
    let cases: [(&str, u32, fn(&mut EpochMetrics, u32)); 7] = [
        ("non-finite", 4, |m, e| {
            if e == 4 {
                set(m, "alpha", f64::NAN)
            }
        }),
        ("q-above-bound", 5, |m, e| {
            if e >= 5 {
                set(m, "q_max", 1e6)
            }
        }),
        // Growing at epochs 3 to 7, five in a row from the flat 0.5 of epoch 2 (7.6x).
        ("critic-loss-growing", 7, |m, e| {
            if e >= 3 {
                set(m, "critic_loss", 0.5 * 1.5f64.powi(e as i32 - 2))
            }
        }),
        ("entropy-collapsed", 6, |m, e| {
            if e == 6 {
                set(m, "entropy", -20.0)
            }
        }),
        ("stuck-at-random", 9, |m, _| {
            m.global_success_rate = Some(0.0)
        }),
        ("blocks-swept", 7, |m, e| {
            if e >= 7 {
                set(m, "off_table_share", 0.8)
            }
        }),
        // No training episode holds a stack: the rule first looks at epoch 9 (ten epochs).
        ("stacks-unseen", 9, |m, _| set(m, "stacked_share", 0.0)),
    ];
    for (rule, epoch, trip) in cases {
        let mut trace = base.clone();
        trace.metrics = (0..12)
            .map(|e| {
                let mut m = healthy(e);
                trip(&mut m, e);
                m
            })
            .collect();
        let name = format!("{rule}.mcap");
        dir.write(&name, &write_trace(&trace));
        let out = format!("r-{rule}");
        let r = report(dir.path(), &[&name, "--out", &out, "--rerun", "off"]);
        assert_eq!(r.code, 0, "{rule}: {}", r.stderr);
        let lines: Vec<&str> = r
            .stdout
            .lines()
            .skip_while(|l| !l.starts_with("health "))
            .take_while(|l| !l.starts_with("health rules"))
            .collect();
        assert!(
            lines[0].starts_with("health     1 of 7 rules fired"),
            "{rule}: {lines:#?}"
        );
        let fired = lines
            .iter()
            .find(|l| l.contains("FIRED"))
            .unwrap_or_else(|| panic!("{rule}: {lines:#?}"));
        assert!(
            fired.trim_start().starts_with(rule)
                && fired.contains(&format!("FIRED at epoch {epoch}:")),
            "{rule}: {fired}"
        );
        let md = std::fs::read_to_string(dir.join(format!("{out}/report.md"))).unwrap();
        assert!(
            md.contains(&format!("| {rule} | **FIRED at epoch {epoch}:")),
            "{md}"
        );
    }
}

#[test]
fn recorded_training_episodes_that_never_stack_fire_stacks_unseen_in_an_older_trace() {
    // A tiny run's recorded training episodes (none stacks a block), moved to epoch 10 with the
    // metrics copied to twelve epochs and stripped of the training's own counts (as a trace
    // written before them): the rule reads the replayed states, so it fires at epoch 10.
    let dir = TempDir::new("stacks_unseen");
    let run = autotelic(dir.path(), &tiny_train("rn", "1", "1", "run"));
    assert_eq!(run.code, 0, "{}", run.stderr);
    let mut trace = read_trace(&std::fs::read(dir.join("run/trace.mcap")).unwrap()).unwrap();
    let mut first = trace.metrics[0].clone();
    first
        .metrics
        .retain(|m| m.name != "lifted_share" && m.name != "stacked_share");
    trace.metrics = (0..12)
        .map(|e| EpochMetrics {
            epoch: e,
            global_success_rate: Some(0.5),
            ..first.clone()
        })
        .collect();
    let train = autotelic::trace::Phase::Train as i32;
    let mut moved = 0;
    for ep in trace
        .episodes
        .iter_mut()
        .filter(|ep| ep.start.phase == train)
    {
        ep.start.epoch = 10;
        moved += 1;
    }
    assert!(moved > 0, "the tiny run records training episodes");
    dir.write("moved.mcap", &write_trace(&trace));
    let r = report(dir.path(), &["moved.mcap", "--out", "r", "--rerun", "off"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let line = r
        .stdout
        .lines()
        .find(|l| l.trim_start().starts_with("stacks-unseen"))
        .unwrap_or_else(|| panic!("{}", r.stdout));
    assert!(
        line.contains(&format!(
            "FIRED at epoch 10: 0 of {moved} recorded training episodes to epoch 10 had a block on another"
        )),
        "{line}"
    );
    // The class table gives the shares that lifted and stacked, per class and phase.
    let header = r
        .stdout
        .lines()
        .find(|l| l.starts_with("phase "))
        .unwrap_or_else(|| panic!("{}", r.stdout));
    assert!(header.ends_with("lifted stacked"), "{header}");
    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    assert!(csv
        .lines()
        .next()
        .unwrap()
        .contains(",lifted_steps,stacked_steps,stacked_at_end,divergence"));
}

#[test]
fn the_trainings_stack_counts_are_the_reports_counts_of_the_replayed_episodes() {
    // Every training episode recorded, and half the cycles started from a stack of two: the
    // training's lifted and stacked shares, counted on its observations, are the report's
    // counts from the re-simulated states, episode for episode.
    let dir = TempDir::new("stack_counts");
    dir.write(
        "stacked.toml",
        b"arch = \"rn\"\nn_blocks = 3\nepochs = 2\ncycles_per_epoch = 3\nupdates_per_cycle = 1\n\
          eval_goals_per_class = 1\ntrace_train_every = 1\nsemantic_stacked_reset_p = 0.5\n",
    );
    let run = autotelic(
        dir.path(),
        &[
            "train",
            "--config",
            "stacked.toml",
            "--out",
            "run",
            "--quiet",
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    let trace = read_trace(&std::fs::read(dir.join("run/trace.mcap")).unwrap()).unwrap();
    let value = |m: &EpochMetrics, name: &str| {
        m.metrics
            .iter()
            .find(|x| x.name == name)
            .and_then(|x| x.value)
            .unwrap_or_else(|| panic!("{name} missing at epoch {}", m.epoch))
    };
    let r = report(
        dir.path(),
        &["run/trace.mcap", "--out", "r", "--rerun", "off"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (phase, epoch, verified, lifted, stacked) = (
        col("phase"),
        col("epoch"),
        col("verified"),
        col("lifted_steps"),
        col("stacked_steps"),
    );
    let rows: Vec<Vec<&str>> = rows.map(|l| l.split(',').collect()).collect();
    let (mut stacks_seen, mut episodes) = (0, 0);
    for m in &trace.metrics {
        let train: Vec<&Vec<&str>> = rows
            .iter()
            .filter(|r| r[phase] == "train" && r[epoch] == m.epoch.to_string())
            .collect();
        let n = value(m, "train_episodes");
        assert_eq!(
            train.len() as f64,
            n,
            "epoch {}: every training episode recorded",
            m.epoch
        );
        assert!(
            train.iter().all(|r| r[verified] == "true"),
            "epoch {}",
            m.epoch
        );
        let count = |c: usize| train.iter().filter(|r| r[c] != "0").count() as f64;
        // Shares of n episodes: times n, rounded, the counts.
        let times_n = |share: f64| (share * n).round();
        assert_eq!(
            times_n(value(m, "lifted_share")),
            count(lifted),
            "epoch {}",
            m.epoch
        );
        assert_eq!(
            times_n(value(m, "stacked_share")),
            count(stacked),
            "epoch {}",
            m.epoch
        );
        stacks_seen += count(stacked) as u32;
        episodes += train.len() as u32;
    }
    assert!(
        stacks_seen > 0 && stacks_seen < episodes,
        "{stacks_seen} of {episodes}: some episodes hold stacks, not all"
    );
    // The health rule reads the training's counts, of every episode.
    let rule = r
        .stdout
        .lines()
        .find(|l| l.trim_start().starts_with("stacks-unseen") && l.contains("fewer than 1%"))
        .unwrap_or_else(|| panic!("{}", r.stdout));
    assert!(
        rule.contains("fewer than 1% of the training episodes"),
        "{rule}"
    );
}
