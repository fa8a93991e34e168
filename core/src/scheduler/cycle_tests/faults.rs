//! Fault types, the fallback's own faults and the retire rule, with a mock controller.

use super::mock::{Bad, Factory, Mock, Ret, Seen, fake_now, run, seen, switch, torques};
use super::{FAULT, Fallback, Gone, Kept};
use crate::config::FaultConfig;
use crate::loader::StepFault;
use crate::scheduler::cycle::{CycleLogic, CycleOutcome};
use crate::scheduler::fault::FaultPolicy;
use crate::scheduler::handoff::Handoff;

#[test]
fn a_host_detected_fault_of_the_active_fallback_gives_zero_torque_for_its_cycle() {
    let f = Factory::default();
    let h = Handoff::default();
    let active = f.failing(1, 10.0, 1, StepFault::Error);
    let fallback = f.bad(2, 4.0, 3, 1, Bad::Torque(f64::INFINITY));
    let mut logic = CycleLogic::new(&h, active, Some(fallback), 0);
    assert_eq!(torques(&mut logic, 0..3), [10.0, 4.0, 4.0]);
    // Its own host-detected fault: zero torque for that cycle, and it goes on.
    assert_eq!(run(&mut logic, 3), (0.0, true, FAULT));
    assert_eq!(run(&mut logic, 4).0, 4.0);
    assert_eq!(
        seen(&h),
        [
            Seen::Fault("error", 1, Ret::Instance(1), Fallback, true),
            Seen::Fault("non-finite", 3, Ret::Nothing, Kept, true),
        ]
    );
}

#[test]
fn a_fallback_that_faults_itself_while_active_is_retired_on_a_panic() {
    let f = Factory::default();
    let h = Handoff::default();
    let active = f.failing(1, 10.0, 1, StepFault::Error);
    let fallback = f.failing(2, 4.0, 3, StepFault::Panic);
    let mut logic = CycleLogic::new(&h, active, Some(fallback), 0);
    assert_eq!(torques(&mut logic, 0..3), [10.0, 4.0, 4.0]);
    assert_eq!(run(&mut logic, 3), (0.0, true, FAULT));
    assert_eq!(run(&mut logic, 4), (0.0, true, CycleOutcome::default()));
    assert_eq!(
        seen(&h),
        [
            Seen::Fault("error", 1, Ret::Instance(1), Fallback, true),
            Seen::Fault("panic", 3, Ret::Instance(2), Gone, false),
        ]
    );
    assert!(logic.active().is_none() && !logic.fallback_armed());
}

/// Limit 100 N·m, budget 50 µs on the fake clock, 3 faults within 10 cycles retire.
fn strict(logic: CycleLogic<'_, Mock>) -> CycleLogic<'_, Mock> {
    let c = FaultConfig {
        torque_limit: 100.0,
        step_budget_us: 50.0,
        retire_after: 3,
        retire_window: 10,
    };
    logic.with_policy(FaultPolicy::of(&c).with_clock(fake_now))
}

/// Every host-detected fault type and its name.
const HOST_FAULTS: [(Bad, &str); 5] = [
    (Bad::Torque(f64::NAN), "non-finite"),
    (Bad::Torque(f64::INFINITY), "non-finite"),
    (Bad::Torque(f64::NEG_INFINITY), "non-finite"),
    (Bad::Torque(-1e6), "over-limit"),
    (Bad::Slow(200_000), "over-budget"),
];

#[test]
fn each_host_detected_fault_gets_zero_torque_in_its_cycle_without_a_fallback() {
    for (bad, name) in HOST_FAULTS {
        let f = Factory::default();
        let h = Handoff::default();
        let mut logic = strict(CycleLogic::new(&h, f.bad(1, 10.0, 2, 2, bad), None, 4));
        assert_eq!(torques(&mut logic, 0..2), [10.0, 10.0]);
        // Twice in a row: both cycles zero torque, flagged; the controller stays (2 < 3).
        assert_eq!(run(&mut logic, 2), (0.0, true, FAULT), "{name}");
        assert_eq!(run(&mut logic, 3), (0.0, true, FAULT), "{name}");
        assert_eq!(run(&mut logic, 4), (10.0, false, CycleOutcome::default()));
        assert_eq!(
            seen(&h),
            [
                Seen::Fault(name, 2, Ret::Nothing, Kept, false),
                Seen::Fault(name, 3, Ret::Nothing, Kept, false),
            ]
        );
        assert_eq!(logic.faults(), 2);
    }
}

#[test]
fn each_fault_type_gets_the_fallbacks_output_in_its_cycle_twice_in_a_row() {
    let all = HOST_FAULTS
        .into_iter()
        .chain([(Bad::Step(StepFault::Error), "error")])
        .chain([(Bad::Step(StepFault::Panic), "panic")]);
    for (bad, name) in all {
        let f = Factory::default();
        let h = Handoff::default();
        let fallback = f.mock(2, 4.0);
        let mut logic = strict(CycleLogic::new(
            &h,
            f.bad(1, 10.0, 2, 1, bad),
            Some(fallback),
            4,
        ));
        assert_eq!(torques(&mut logic, 0..2), [10.0, 10.0]);
        assert_eq!(run(&mut logic, 2), (4.0, false, FAULT), "{name}");
        // A second controller with the same fault: the fallback takes over again.
        assert!(
            h.immediate
                .push(switch(1, f.bad(3, 8.0, 5, 1, bad)))
                .is_ok()
        );
        torques(&mut logic, 3..5);
        assert_eq!(run(&mut logic, 5), (4.0, false, FAULT), "{name}");
        assert!(!logic.blending(), "{name}");
        assert_eq!(
            seen(&h),
            [
                Seen::Fault(name, 2, Ret::Instance(1), Fallback, true),
                Seen::Applied(1, 3, Ret::Nothing),
                Seen::Fault(name, 5, Ret::Instance(3), Fallback, true),
            ]
        );
    }
}

#[test]
fn a_fault_during_a_blend_gives_a_safe_output_not_the_blend() {
    let f = Factory::default();
    let h = Handoff::default();
    let mut logic = strict(CycleLogic::new(&h, f.mock(1, 10.0), None, 4));
    torques(&mut logic, 0..2);
    assert!(
        h.immediate
            .push(switch(1, f.bad(2, 2.0, 3, 1, Bad::Torque(500.0))))
            .is_ok()
    );
    assert_eq!(
        run(&mut logic, 2).0,
        10.0,
        "the blend starts at the old output"
    );
    assert_eq!(run(&mut logic, 3), (0.0, true, FAULT));
    assert!(!logic.blending());
    assert_eq!(
        run(&mut logic, 4).0,
        2.0,
        "no blend resumes after the fault"
    );
}

#[test]
fn host_detected_faults_retire_the_controller_by_the_rule() {
    let f = Factory::default();
    let h = Handoff::default();
    // Faults at 2, 3 and 4: the third within 10 cycles retires it.
    let mut logic = strict(CycleLogic::new(
        &h,
        f.bad(1, 10.0, 2, 3, Bad::Torque(f64::NAN)),
        None,
        0,
    ));
    torques(&mut logic, 0..4);
    assert_eq!(run(&mut logic, 4), (0.0, true, FAULT));
    assert_eq!(run(&mut logic, 5), (0.0, true, CycleOutcome::default()));
    let s = seen(&h);
    assert_eq!(
        s[2],
        Seen::Fault("non-finite", 4, Ret::Instance(1), Gone, false)
    );
    assert!(logic.active().is_none());
    assert_eq!(logic.faults(), 3);
}
