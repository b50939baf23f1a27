use std::sync::atomic::AtomicU32;

use super::*;
use crate::bus::{BusCapacity, Subscriber};
use crate::clock::Clock;

fn bus() -> Bus {
    Bus::new(Clock::new(), BusCapacity::default())
}

async fn next_kind(sub: &mut Subscriber<SupervisorEvent>, kind: &str) -> Stamped<SupervisorEvent> {
    loop {
        let e = sub.recv().await.unwrap();
        if e.msg.kind == kind {
            return e;
        }
    }
}
use crate::bus::Stamped;

#[test]
fn backoff_doubles_from_the_initial_delay_and_is_capped() {
    let b = Backoff {
        initial: Duration::from_millis(100),
        max: Duration::from_millis(1000),
        multiplier: 2.0,
        reset_after: Duration::from_secs(1),
    };
    let delays: Vec<u128> = (0..6).map(|n| b.delay(n).as_millis()).collect();
    assert_eq!(delays, [100, 200, 400, 800, 1000, 1000]);
}

#[tokio::test(start_paused = true)]
async fn a_failing_link_is_restarted_with_exponential_backoff_and_every_restart_is_reported() {
    let bus = bus();
    let mut events = bus.subscribe::<SupervisorEvent>();
    let backoff = Backoff {
        initial: Duration::from_millis(100),
        max: Duration::from_secs(5),
        multiplier: 2.0,
        reset_after: Duration::from_secs(60),
    };
    let mut sup = Supervisor::new(bus.clone(), backoff);
    let starts = Arc::new(AtomicU32::new(0));
    let s = starts.clone();
    sup.spawn("link", Stage::Link, Restart::Backoff, false, move |ctx| {
        let s = s.clone();
        async move {
            let n = s.fetch_add(1, Ordering::SeqCst);
            if n < 3 {
                return Err(format!("port closed (attempt {n})").into());
            }
            ctx.cancel.cancelled().await;
            Ok(())
        }
    });
    let t0 = Instant::now();
    let mut restart_times = Vec::new();
    for expected_backoff in [100, 200, 400] {
        let e = next_kind(&mut events, "restarting").await;
        assert_eq!(e.msg.backoff_ms, Some(expected_backoff));
        assert!(e.msg.detail.contains("port closed"));
        restart_times.push(t0.elapsed().as_millis());
    }
    // Each restart waits out the previous backoff: 0, 100, 300 ms after the first failure.
    assert_eq!(restart_times, [0, 100, 300]);
    let started = next_kind(&mut events, "started").await;
    assert_eq!(started.msg.restarts, 3);
    let report = sup.shutdown(Duration::from_secs(1)).await;
    assert!(report.stragglers.is_empty());
    assert_eq!(starts.load(Ordering::SeqCst), 4);
}

#[tokio::test(start_paused = true)]
async fn a_panicking_actor_is_caught_and_restarted() {
    let bus = bus();
    let mut events = bus.subscribe::<SupervisorEvent>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let starts = Arc::new(AtomicU32::new(0));
    let s = starts.clone();
    sup.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let s = s.clone();
            async move {
                if s.fetch_add(1, Ordering::SeqCst) == 0 {
                    panic!("index out of bounds in a parser");
                }
                ctx.cancel.cancelled().await;
                Ok(())
            }
        },
    );
    let failed = next_kind(&mut events, "failed").await;
    assert!(
        failed.msg.detail.contains("panicked: index out of bounds"),
        "{}",
        failed.msg.detail
    );
    next_kind(&mut events, "restarting").await;
    let again = next_kind(&mut events, "started").await;
    assert_eq!(again.msg.restarts, 1);
    sup.shutdown(Duration::from_secs(1)).await;
}

#[tokio::test(start_paused = true)]
async fn a_critical_actor_that_fails_is_escalated_and_not_restarted_when_final() {
    let bus = bus();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mut esc = sup.escalations().unwrap();
    let starts = Arc::new(AtomicU32::new(0));
    let s = starts.clone();
    sup.spawn(
        "safety",
        Stage::Control,
        Restart::Never,
        true,
        move |_ctx| {
            s.fetch_add(1, Ordering::SeqCst);
            async move { Err::<(), ActorError>("policy table corrupt".into()) }
        },
    );
    let e = esc.recv().await.unwrap();
    assert_eq!(
        e,
        Escalation {
            actor: "safety",
            error: "policy table corrupt".into(),
            fatal: true
        }
    );
    tokio::time::sleep(Duration::from_secs(60)).await;
    assert_eq!(
        starts.load(Ordering::SeqCst),
        1,
        "a Never actor is not restarted"
    );
    sup.shutdown(Duration::from_secs(1)).await;
}

#[tokio::test(start_paused = true)]
async fn a_run_once_actor_owns_its_mailbox_runs_once_and_its_failure_is_reported_not_restarted() {
    let bus = bus();
    let mut events = bus.subscribe::<SupervisorEvent>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    // The actor owns a receiver: it cannot be built a second time.
    let (tx, mut rx) = mpsc::channel::<u32>(1);
    sup.spawn_once("offboard", Stage::Control, false, move |_ctx| async move {
        let n = rx.recv().await.unwrap_or(0);
        Err::<(), ActorError>(format!("flight {n} aborted").into())
    });
    tx.send(7).await.unwrap();
    let failed = next_kind(&mut events, "failed").await;
    assert!(
        failed.msg.detail.contains("flight 7 aborted"),
        "{}",
        failed.msg.detail
    );
    tokio::time::sleep(Duration::from_secs(60)).await;
    // Nothing restarted it: no "restarting" and no second "started" followed the failure.
    while let Some(e) = events.try_recv() {
        assert!(
            e.msg.kind != "restarting" && e.msg.kind != "started",
            "a run-once actor came back: {:?}",
            e.msg
        );
    }
    sup.shutdown(Duration::from_secs(1)).await;
}

#[tokio::test(start_paused = true)]
async fn shutdown_stops_sources_first_and_loggers_last() {
    let bus = bus();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (tx, mut rx) = mpsc::channel::<&'static str>(8);
    for (name, stage) in [
        ("logger", Stage::Logger),
        ("vehicle", Stage::Link),
        ("offboard", Stage::Control),
        ("mocap", Stage::Source),
    ] {
        let tx = tx.clone();
        sup.spawn(name, stage, Restart::Backoff, false, move |ctx| {
            let tx = tx.clone();
            async move {
                ctx.cancel.cancelled().await;
                // Later stages must still be running when an earlier one stops: stopping takes
                // time (a flush), and the next stage waits for it.
                tokio::time::sleep(Duration::from_millis(10)).await;
                tx.send(name).await.ok();
                Ok(())
            }
        });
    }
    drop(tx);
    let report = sup.shutdown(Duration::from_secs(5)).await;
    assert!(report.stragglers.is_empty());
    let mut order = Vec::new();
    while let Some(n) = rx.recv().await {
        order.push(n);
    }
    assert_eq!(order, ["mocap", "offboard", "vehicle", "logger"]);
}

#[tokio::test(start_paused = true)]
async fn an_actor_that_ignores_cancellation_is_reported_as_a_straggler_at_the_deadline() {
    let bus = bus();
    let mut events = bus.subscribe::<SupervisorEvent>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn(
        "stuck",
        Stage::Control,
        Restart::Never,
        false,
        |_ctx| async {
            std::future::pending::<()>().await;
            Ok(())
        },
    );
    sup.spawn(
        "logger",
        Stage::Logger,
        Restart::Never,
        false,
        |ctx| async move {
            ctx.cancel.cancelled().await;
            Ok(())
        },
    );
    let t0 = Instant::now();
    let report = sup.shutdown(Duration::from_millis(500)).await;
    assert_eq!(report.stragglers, ["stuck"]);
    assert!(
        t0.elapsed() <= Duration::from_millis(550),
        "the deadline bounds the shutdown, plus the loggers' tenth"
    );
    let e = next_kind(&mut events, "straggler").await;
    assert_eq!(e.msg.actor, "stuck");
}
