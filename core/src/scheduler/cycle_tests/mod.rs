//! The per-cycle logic with a mock controller: no processes, no plug-in files.

mod faults;
mod mock;

use super::cycle::{CycleLogic, CycleOutcome};
use super::handoff::{
    BUSY, CHANGE_QUEUE, DONE_QUEUE, FaultOutcome, Handoff, Retired, RtDone, RtRefusal,
};
use crate::abi::HISTORY;
use crate::loader::StepFault;
use approx::assert_relative_eq;
/// Outcomes: a change was applied or refused, the controller faulted, or both.
const CHANGE: CycleOutcome = CycleOutcome {
    changed: true,
    fault: false,
};
const FAULT: CycleOutcome = CycleOutcome {
    changed: false,
    fault: true,
};
const CHANGE_AND_FAULT: CycleOutcome = CycleOutcome {
    changed: true,
    fault: true,
};

use FaultOutcome::{Fallback, Kept, Retired as Gone};
use mock::{Bad, Factory, Mock, Ret, Seen, params, run, seen, switch, torques};

#[test]
fn the_blend_ramp_has_the_right_value_on_every_blend_cycle() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 4);
    assert_eq!(torques(&mut logic, 0..5), [10.0; 5]);
    assert!(h.immediate.push(switch(7, f.mock(2, 2.0))).is_ok());
    // Swap at cycle 5: the old output exactly, then old − new decaying as 3/4, 2/4, 1/4, 0.
    let expect = [
        10.0,
        2.0 + 8.0 * 0.75,
        2.0 + 8.0 * 0.5,
        2.0 + 8.0 * 0.25,
        2.0,
        2.0,
    ];
    for (k, e) in (5..11).zip(expect) {
        assert_relative_eq!(run(&mut logic, k).0, e, max_relative = 1e-15);
        assert_eq!(logic.blending(), k < 8, "cycle {k}");
    }
    assert_eq!(seen(&h), [Seen::Applied(7, 5, Ret::Instance(1))]);
    assert_eq!(logic.active().unwrap().started, Some((HISTORY, 10.0)));
    assert_eq!(f.drops(), 1, "the old controller is freed with its outcome");
}

#[test]
fn a_swap_during_a_blend_continues_what_was_commanded() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 4);
    torques(&mut logic, 0..2);
    assert!(h.immediate.push(switch(1, f.mock(2, 2.0))).is_ok());
    // 10 (start), then 8: the blend has 2 of 4 cycles left when the next swap comes.
    assert_eq!(torques(&mut logic, 2..4), [10.0, 8.0]);
    assert!(h.immediate.push(switch(2, f.mock(3, 0.0))).is_ok());
    // The old controller gives 2, plus the remaining offset 8·2/4 = 6: the new blend starts there.
    let u = torques(&mut logic, 4..9);
    let expect = [6.0, 4.5, 3.0, 1.5, 0.0];
    for (u, e) in u.iter().zip(expect) {
        assert_relative_eq!(*u, e, max_relative = 1e-15);
    }
}

#[test]
fn a_swap_on_cycle_0_starts_from_nothing() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 0);
    assert!(h.immediate.push(switch(3, f.mock(2, 2.0))).is_ok());
    let (u, faulted, o) = run(&mut logic, 0);
    assert_eq!((u, faulted), (2.0, false));
    assert_eq!(o, CHANGE);
    assert_eq!(logic.active().unwrap().started, Some((0, 0.0)));
    assert_eq!(seen(&h), [Seen::Applied(3, 0, Ret::Instance(1))]);
    assert_eq!(run(&mut logic, 1).2, CycleOutcome::default());
}

#[test]
fn a_fault_on_the_swap_cycle_reports_the_swap_first_then_the_fault() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 4);
    torques(&mut logic, 0..3);
    let new = f.failing(2, 2.0, 3, StepFault::Error);
    assert!(h.immediate.push(switch(5, new)).is_ok());
    let (u, faulted, o) = run(&mut logic, 3);
    assert_eq!((u, faulted), (0.0, true));
    assert_eq!(o, CHANGE_AND_FAULT);
    assert_eq!(
        seen(&h),
        [
            Seen::Applied(5, 3, Ret::Instance(1)),
            Seen::Fault("error", 3, Ret::Instance(2), Gone, false),
        ]
    );
    assert!(!logic.blending(), "no blend into zero torque");
    assert!(logic.active().is_none());
}

#[test]
fn a_fault_without_fallback_gives_flagged_zero_torque_until_a_switch() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.failing(1, 10.0, 2, StepFault::Panic), None, 4);
    assert_eq!(torques(&mut logic, 0..2), [10.0, 10.0]);
    let (u, faulted, o) = run(&mut logic, 2);
    assert_eq!((u, faulted, o.fault), (0.0, true, true));
    assert_eq!(
        seen(&h),
        [Seen::Fault("panic", 2, Ret::Instance(1), Gone, false)]
    );
    // Every following cycle is zero torque flagged faulted, but is no new fault.
    for k in 3..6 {
        assert_eq!(run(&mut logic, k), (0.0, true, CycleOutcome::default()));
    }
    assert_eq!(
        logic.faults(),
        1,
        "one fault, not one per zero-torque cycle"
    );
    // A parameter change has nothing to go into.
    assert!(h.immediate.push(params(8, 1, 1.0, false)).is_ok());
    assert!(run(&mut logic, 6).1, "still zero torque");
    assert_eq!(
        seen(&h),
        [Seen::Refused(8, 6, RtRefusal::NoActive, Ret::Params(1.0))]
    );
    // A switch brings a controller back, without a blend from zero torque.
    assert!(h.immediate.push(switch(9, f.mock(2, 3.0))).is_ok());
    assert_eq!(run(&mut logic, 7).0, 3.0);
    assert_eq!(seen(&h), [Seen::Applied(9, 7, Ret::Nothing)]);
    assert!(!logic.blending());
}

#[test]
fn a_fault_with_a_fallback_gives_its_output_in_the_same_cycle_without_a_blend() {
    let f = Factory::default();
    let h = Handoff::default();
    let active = f.failing(1, 10.0, 2, StepFault::Error);
    let mut logic = CycleLogic::new(&h, active, Some(f.mock(2, 4.0)), 3);
    torques(&mut logic, 0..2);
    let (u, faulted, o) = run(&mut logic, 2);
    assert_eq!((u, faulted, o.fault), (4.0, false, true));
    assert_eq!(logic.active().unwrap().started, Some((2, 10.0)));
    assert!(
        !logic.blending(),
        "nothing blends from a faulted controller"
    );
    assert_eq!(torques(&mut logic, 3..6), [4.0; 3]);
    assert_eq!(
        seen(&h),
        [Seen::Fault("error", 2, Ret::Instance(1), Fallback, true)]
    );
    assert_eq!(logic.faults(), 1);
}

#[test]
fn the_fallback_stays_armed_for_a_second_fault() {
    // Used to be `a_second_fault_after_the_fallback_took_over_gives_zero_torque`: the fallback
    // was used up by the first fault.
    let f = Factory::default();
    let h = Handoff::default();
    let active = f.failing(1, 10.0, 1, StepFault::Error);
    let mut logic = CycleLogic::new(&h, active, Some(f.mock(2, 4.0)), 0);
    assert_eq!(torques(&mut logic, 0..3), [10.0, 4.0, 4.0]);
    // A switch replaces the fallback, which stands by again; the new controller faults too.
    let second = f.bad(3, 7.0, 5, 1, Bad::Torque(f64::NAN));
    assert!(h.immediate.push(switch(9, second)).is_ok());
    assert_eq!(torques(&mut logic, 3..5), [7.0, 7.0]);
    assert!(logic.fallback_armed());
    let (u, faulted, o) = run(&mut logic, 5);
    assert_eq!((u, faulted, o.fault), (4.0, false, true));
    assert_eq!(logic.active().unwrap().id, 2);
    assert_eq!(logic.active().unwrap().started, Some((HISTORY, 7.0)));
    assert_eq!(
        f.drops(),
        0,
        "faulted controllers are freed off the loop, not here"
    );
    assert_eq!(
        seen(&h),
        [
            Seen::Fault("error", 1, Ret::Instance(1), Fallback, true),
            Seen::Applied(9, 3, Ret::Nothing),
            Seen::Fault("non-finite", 5, Ret::Instance(3), Fallback, true),
        ]
    );
    assert_eq!(logic.faults(), 2);
}

#[test]
fn a_fallback_that_fails_to_start_is_returned_and_zero_torque_follows() {
    let f = Factory::default();
    let h = Handoff::default();
    let fallback = Mock {
        start_fails: true,
        ..f.mock(2, 4.0)
    };
    let mut logic = CycleLogic::new(
        &h,
        f.failing(1, 10.0, 0, StepFault::Error),
        Some(fallback),
        0,
    );
    assert_eq!(run(&mut logic, 0), (0.0, true, FAULT));
    assert_eq!(run(&mut logic, 1), (0.0, true, CycleOutcome::default()));
    assert_eq!(
        seen(&h),
        [
            Seen::Refused(
                0,
                0,
                RtRefusal::StartFailed(StepFault::Error),
                Ret::Instance(2)
            ),
            Seen::Fault("error", 0, Ret::Instance(1), Gone, false),
        ]
    );
}

#[test]
fn a_panic_in_swap_params_is_refused_and_retires_the_controller_like_a_fault() {
    for with_fallback in [false, true] {
        let f = Factory::default();
        let h = Handoff::default();
        let fallback = with_fallback.then(|| f.mock(2, 4.0));
        let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), fallback, 0);
        torques(&mut logic, 0..2);
        assert!(h.immediate.push(params(4, 1, 20.0, true)).is_ok());
        let (u, faulted, o) = run(&mut logic, 2);
        let expect = if with_fallback { 4.0 } else { 0.0 };
        assert_eq!(u, expect);
        assert_eq!(faulted, !with_fallback);
        assert_eq!(o, CHANGE_AND_FAULT);
        assert_eq!(
            seen(&h),
            [
                Seen::Refused(4, 2, RtRefusal::Panicked, Ret::Params(20.0)),
                Seen::Fault(
                    "panic",
                    2,
                    Ret::Instance(1),
                    if with_fallback { Fallback } else { Gone },
                    with_fallback
                ),
            ]
        );
        assert_eq!(logic.faults(), 1);
    }
}

#[test]
fn parameters_swap_in_and_those_of_another_controller_are_refused() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 4);
    assert!(h.immediate.push(params(1, 1, 12.0, false)).is_ok());
    assert_eq!(
        torques(&mut logic, 0..2),
        [12.0, 12.0],
        "applied, not blended"
    );
    assert!(h.immediate.push(params(2, 9, 30.0, false)).is_ok());
    assert_eq!(run(&mut logic, 2).0, 12.0);
    assert_eq!(
        seen(&h),
        [
            Seen::Applied(1, 0, Ret::Params(10.0)),
            Seen::Refused(2, 2, RtRefusal::WrongPlugin, Ret::Params(30.0)),
        ]
    );
}

#[test]
fn a_controller_that_fails_to_start_is_refused_and_the_old_one_stays() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 4);
    let bad = Mock {
        start_fails: true,
        ..f.mock(2, 2.0)
    };
    assert!(h.immediate.push(switch(3, bad)).is_ok());
    assert_eq!(run(&mut logic, 0).0, 10.0);
    assert_eq!(
        seen(&h),
        [Seen::Refused(
            3,
            0,
            RtRefusal::StartFailed(StepFault::Error),
            Ret::Instance(2)
        )]
    );
    assert_eq!(logic.active().unwrap().id, 1);
}

#[test]
fn one_change_per_cycle_and_a_scheduled_one_first_at_its_cycle() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 0);
    assert!(h.scheduled.push((2, switch(1, f.mock(2, 2.0)))).is_ok());
    for (id, gain) in [(2, 11.0), (3, 12.0), (4, 13.0)] {
        assert!(h.immediate.push(params(id, 1, gain, false)).is_ok());
    }
    // Cycles 0 and 1 apply one immediate change each; cycle 2 the scheduled swap, although an
    // immediate change still waits; cycle 3 that one, meant for the old controller.
    assert_eq!(torques(&mut logic, 0..4), [11.0, 12.0, 2.0, 2.0]);
    assert_eq!(
        seen(&h),
        [
            Seen::Applied(2, 0, Ret::Params(10.0)),
            Seen::Applied(3, 1, Ret::Params(11.0)),
            Seen::Applied(1, 2, Ret::Instance(1)),
            Seen::Refused(4, 3, RtRefusal::WrongPlugin, Ret::Params(13.0)),
        ]
    );
}

#[test]
fn a_full_change_queue_refuses_and_frees_the_change() {
    let f = Factory::default();
    let h = Handoff::<Mock>::default();
    for i in 0..CHANGE_QUEUE as u64 {
        assert_eq!(h.offer(switch(i, f.mock(i, 1.0))), Ok(()));
    }
    assert_eq!(h.offer(switch(99, f.mock(99, 1.0))), Err(BUSY));
    assert_eq!(
        f.drops(),
        1,
        "the refused controller is freed by the caller"
    );
    // The loop takes them one per cycle.
    let mut logic = CycleLogic::new(&h, f.mock(100, 10.0), None, 0);
    assert_eq!(run(&mut logic, 0).0, 1.0);
    assert_eq!(h.immediate.len(), CHANGE_QUEUE - 1);
    assert_eq!(h.offer(switch(98, f.mock(98, 1.0))), Ok(()));
}

#[test]
fn a_full_outcome_queue_does_not_stop_the_loop() {
    let f = Factory::default();
    let h = Handoff::default();
    for _ in 0..DONE_QUEUE {
        let filler = RtDone::Applied {
            id: 0,
            cycle: 0,
            retired: Retired::Nothing,
        };
        assert!(h.done.push(filler).is_ok());
    }
    let mut logic = CycleLogic::new(&h, f.mock(1, 10.0), None, 0);
    assert!(h.immediate.push(switch(5, f.mock(2, 2.0))).is_ok());
    // The swap applies; its outcome is lost and counted, and the old controller it carried is
    // leaked rather than freed on this (the real-time) thread.
    assert_eq!(run(&mut logic, 0).0, 2.0);
    assert_eq!(f.drops(), 0);
    assert_eq!(h.lost.load(std::sync::atomic::Ordering::Relaxed), 1);
    assert_eq!(h.done.len(), DONE_QUEUE);
}
