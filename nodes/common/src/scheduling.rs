//! The calling thread's scheduling: niceness, SCHED_FIFO, SCHED_IDLE. Threads started after a
//! call inherit it (so a node sets it before Zenoh starts its threads).

/// Sets the calling thread's niceness.
pub fn set_niceness(nice: i32) -> std::io::Result<()> {
    // SAFETY: gettid has no arguments and touches no memory.
    let tid = unsafe { libc::syscall(libc::SYS_gettid) } as libc::id_t;
    // SAFETY: setpriority on the calling thread; no memory is touched.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, nice) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Makes the calling thread SCHED_FIFO at `priority` (1 … 99; root or CAP_SYS_NICE).
pub fn set_realtime(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid parameter.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Makes the calling thread SCHED_IDLE: it runs only when nothing else wants the core. Never
/// fails for an unprivileged thread, so errors are ignored.
pub fn set_idle() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid parameter.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
}
