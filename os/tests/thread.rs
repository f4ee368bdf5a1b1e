//! CPU affinity round-trips on the calling thread, the control CPU left to the control thread,
//! and SCHED_FIFO refused for priorities outside 1..=99 whatever the privileges.

use os::thread::{
    cpus_except, current_affinity, current_fifo_priority, leave_cpu, pin_current_thread,
    set_affinity, set_fifo, AffinityError, MAX_CPU,
};
use os::Errno;

#[test]
fn affinity_round_trips() {
    // In a thread of its own: the mask stays with the thread, not with the test harness.
    std::thread::spawn(|| {
        let allowed = current_affinity().unwrap();
        assert!(!allowed.is_empty());
        assert!(allowed.windows(2).all(|w| w[0] < w[1]));
        let cpu = allowed[0];
        pin_current_thread(cpu).unwrap();
        assert_eq!(current_affinity().unwrap(), vec![cpu]);
        set_affinity(&allowed).unwrap();
        assert_eq!(current_affinity().unwrap(), allowed);
        assert_eq!(
            cpus_except(cpu).unwrap(),
            allowed[1..].to_vec(),
            "every allowed CPU but the one named"
        );
    })
    .join()
    .unwrap();
}

#[test]
fn a_cpu_beyond_the_mask_is_refused_before_the_kernel_is_asked() {
    let err = pin_current_thread(MAX_CPU + 1).unwrap_err();
    assert_eq!(err, AffinityError::CpuOutOfRange { cpu: MAX_CPU + 1 });
    assert_eq!(err.errno(), Errno::EINVAL);
    assert!(err.to_string().contains(&MAX_CPU.to_string()), "{err}");
}

#[test]
fn priorities_outside_1_to_99_are_refused() {
    std::thread::spawn(|| {
        for priority in [0, 100] {
            let err = set_fifo(priority).unwrap_err();
            assert_eq!((err.priority, err.errno), (priority, Errno::EINVAL));
        }
        assert_eq!(current_fifo_priority(), None);
    })
    .join()
    .unwrap();
}

#[test]
fn leaving_the_control_cpu_moves_this_thread_and_its_children_off_it() {
    std::thread::spawn(|| {
        let allowed = current_affinity().unwrap();
        let cpu = *allowed.last().unwrap();
        match leave_cpu(cpu).unwrap() {
            // One CPU only: nothing to move to, and nothing is changed.
            None => assert_eq!(allowed.len(), 1),
            Some(others) => {
                assert!(!others.contains(&cpu));
                assert_eq!(current_affinity().unwrap(), others);
                let child = std::thread::spawn(|| current_affinity().unwrap())
                    .join()
                    .unwrap();
                assert_eq!(
                    child, others,
                    "a thread spawned afterwards inherits the mask"
                );
            }
        }
    })
    .join()
    .unwrap();
}
