//! A mutex with priority inheritance, for the locks the watchdog takes.
//!
//! The watchdog (`SCHED_FIFO`) takes the gate's lock to publish a stop, and the
//! counters' lock to count it. Threads of normal priority hold the same locks: Zenoh's
//! receive thread while it publishes a command decided on a scan's callback, the stats
//! task while it copies the counters. With a plain mutex, a holder preempted by any
//! other normal thread keeps the watchdog waiting for as long as that thread runs (the
//! classic priority inversion). A POSIX mutex with `PTHREAD_PRIO_INHERIT` lends the
//! waiting watchdog's priority to the holder until it unlocks, as ROS 2's real-time
//! guidelines ask of locks on a control path. std's and parking_lot's mutexes have no
//! such protocol. `priority-inheriting-lock` (lock_api over Linux PI futexes) has, but
//! builds on Linux alone; this is glibc's own PI mutex, a plain pthread mutex on other
//! Unixes, in a few lines over libc. The tests below stage the inversion it prevents.
//!
//! There is no poisoning: a panic while held unlocks it on unwinding, and the callers
//! only ever count and publish under it.

use std::cell::UnsafeCell;
use std::ops::{Deref, DerefMut};

pub struct PiMutex<T> {
    raw: imp::Raw,
    data: UnsafeCell<T>,
}

// SAFETY: the data is reached only through a guard, which holds the lock.
unsafe impl<T: Send> Send for PiMutex<T> {}
unsafe impl<T: Send> Sync for PiMutex<T> {}

impl<T> PiMutex<T> {
    pub fn new(value: T) -> PiMutex<T> {
        PiMutex { raw: imp::Raw::new(), data: UnsafeCell::new(value) }
    }

    pub fn lock(&self) -> PiGuard<'_, T> {
        self.raw.lock();
        PiGuard { m: self, _here: std::marker::PhantomData }
    }

    /// Whether the lock inherits priority (false where the platform refused it).
    pub fn inherits(&self) -> bool {
        self.raw.inherits()
    }
}

impl<T: Default> Default for PiMutex<T> {
    fn default() -> Self {
        PiMutex::new(T::default())
    }
}

pub struct PiGuard<'a, T> {
    m: &'a PiMutex<T>,
    /// Not Send: a pthread mutex is unlocked by the thread that locked it.
    _here: std::marker::PhantomData<*const ()>,
}

impl<T> Deref for PiGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        // SAFETY: this guard holds the lock.
        unsafe { &*self.m.data.get() }
    }
}

impl<T> DerefMut for PiGuard<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        // SAFETY: this guard holds the lock, and is borrowed mutably.
        unsafe { &mut *self.m.data.get() }
    }
}

impl<T> Drop for PiGuard<'_, T> {
    fn drop(&mut self) {
        self.m.raw.unlock();
    }
}

mod imp {
    use std::cell::UnsafeCell;

    /// Boxed: a pthread mutex must not move once initialised.
    pub struct Raw {
        m: Box<UnsafeCell<libc::pthread_mutex_t>>,
        pi: bool,
    }

    impl Raw {
        pub fn new() -> Raw {
            let m = Box::new(UnsafeCell::new(libc::PTHREAD_MUTEX_INITIALIZER));
            // Refused (or not Linux): the static initialiser's plain mutex stands.
            #[cfg(target_os = "linux")]
            // SAFETY: the attribute lives on this frame and is destroyed after use; the
            // mutex is initialised once, in place, before anything can lock it.
            let pi = unsafe {
                let mut attr = std::mem::MaybeUninit::<libc::pthread_mutexattr_t>::uninit();
                if libc::pthread_mutexattr_init(attr.as_mut_ptr()) != 0 {
                    false
                } else {
                    let ok = libc::pthread_mutexattr_setprotocol(attr.as_mut_ptr(), libc::PTHREAD_PRIO_INHERIT) == 0 && libc::pthread_mutex_init(m.get(), attr.as_ptr()) == 0;
                    libc::pthread_mutexattr_destroy(attr.as_mut_ptr());
                    ok
                }
            };
            #[cfg(not(target_os = "linux"))]
            let pi = false;
            Raw { m, pi }
        }

        pub fn lock(&self) {
            // SAFETY: an initialised mutex that does not move. It is not recursive and
            // no caller locks it twice on one thread, so the only error (EDEADLK) cannot
            // happen; EOWNERDEAD needs a robust mutex, which this is not.
            let rc = unsafe { libc::pthread_mutex_lock(self.m.get()) };
            debug_assert_eq!(rc, 0, "pthread_mutex_lock");
        }

        pub fn unlock(&self) {
            // SAFETY: called only by the guard, on the thread that locked it.
            unsafe { libc::pthread_mutex_unlock(self.m.get()) };
        }

        pub fn inherits(&self) -> bool {
            self.pi
        }
    }

    impl Drop for Raw {
        fn drop(&mut self) {
            // SAFETY: no guard outlives the mutex, so it is unlocked here.
            unsafe { libc::pthread_mutex_destroy(self.m.get()) };
        }
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Barrier, Mutex};
    use std::time::{Duration, Instant};

    /// Pins this thread to CPU 0; false when refused.
    fn pin() -> bool {
        // SAFETY: sets this thread's own affinity.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(0, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        }
    }

    fn thread_cpu() -> Duration {
        let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: writes the calling thread's CPU clock into `t`.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
        Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
    }

    /// What the staging needs of a lock: run `f` while holding it.
    trait Lock: Send + Sync + 'static {
        fn with(&self, f: impl FnOnce());
    }
    impl Lock for PiMutex<()> {
        fn with(&self, f: impl FnOnce()) {
            let _g = self.lock();
            f()
        }
    }
    impl Lock for Mutex<()> {
        fn with(&self, f: impl FnOnce()) {
            let _g = self.lock().unwrap();
            f()
        }
    }

    /// The classic inversion on one CPU: a normal thread holds the lock; a FIFO 20
    /// thread waits for it; a FIFO 10 thread spins for 150 ms, and only then does the
    /// holder need 20 ms of CPU to finish. The spin is short because the kernel
    /// throttles real-time threads past 950 ms in a second, which would let the holder
    /// run anyway. Returns whether the waiter got the lock before the spinner
    /// was done, or None when real-time scheduling is refused here.
    fn waiter_gets_in_before_the_spinner_ends<L: Lock>(lock: Arc<L>) -> Option<bool> {
        let (held, spun, waiting, refused) = (Arc::new(Barrier::new(2)), Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let go = Arc::new(AtomicBool::new(false));
        let holder = {
            let (lock, held, go) = (lock.clone(), held.clone(), go.clone());
            std::thread::spawn(move || {
                pin();
                lock.with(|| {
                    held.wait();
                    // Busy until the spinner is on the CPU, so that its 20 ms of work
                    // compete with it.
                    while !go.load(Ordering::SeqCst) {}
                    let start = thread_cpu();
                    while thread_cpu() - start < Duration::from_millis(20) {}
                });
            })
        };
        held.wait();
        let waiter = {
            let (lock, spun, waiting, refused) = (lock.clone(), spun.clone(), waiting.clone(), refused.clone());
            std::thread::spawn(move || {
                if !(crate::sched::realtime(20).is_ok() && pin()) {
                    refused.store(true, Ordering::SeqCst);
                }
                waiting.store(true, Ordering::SeqCst);
                let mut before = false;
                lock.with(|| before = !spun.load(Ordering::SeqCst));
                before
            })
        };
        while !waiting.load(Ordering::SeqCst) {
            std::thread::yield_now();
        }
        // Long enough for the waiter to block on the lock.
        std::thread::sleep(Duration::from_millis(20));
        let started = Arc::new(AtomicBool::new(false));
        let spinner = {
            let (spun, refused, started) = (spun.clone(), refused.clone(), started.clone());
            std::thread::spawn(move || {
                // FIFO before it says so, so that nothing normal delays its move to CPU 0.
                let fifo = crate::sched::realtime(10).is_ok();
                started.store(true, Ordering::SeqCst);
                if !(fifo && pin()) {
                    refused.store(true, Ordering::SeqCst);
                }
                let t = Instant::now();
                while t.elapsed() < Duration::from_millis(150) {}
                spun.store(true, Ordering::SeqCst);
            })
        };
        while !started.load(Ordering::SeqCst) {
            std::thread::yield_now();
        }
        std::thread::sleep(Duration::from_millis(5));
        go.store(true, Ordering::SeqCst);
        spinner.join().unwrap();
        holder.join().unwrap();
        let before = waiter.join().unwrap();
        (!refused.load(Ordering::SeqCst)).then_some(before)
    }

    #[test]
    fn a_waiting_realtime_thread_lends_its_priority_to_the_holder() {
        let pi = Arc::new(PiMutex::new(()));
        assert!(pi.inherits());
        let Some(inherited) = waiter_gets_in_before_the_spinner_ends(pi) else {
            eprintln!("SCHED_FIFO refused on this machine: the inversion cannot be staged; only the attribute was checked");
            return;
        };
        assert!(inherited, "the FIFO 20 waiter got the lock only after the FIFO 10 spinner ended: no priority inheritance");
        // The same staging with std's mutex shows the inversion it prevents.
        let inverted = waiter_gets_in_before_the_spinner_ends(Arc::new(Mutex::new(())));
        assert_eq!(inverted, Some(false), "std's mutex was expected to keep the waiter behind the spinner");
    }

    #[test]
    fn it_excludes() {
        let m = Arc::new(PiMutex::new(0u64));
        let hs: Vec<_> = (0..4)
            .map(|_| {
                let m = m.clone();
                std::thread::spawn(move || (0..10_000).for_each(|_| *m.lock() += 1))
            })
            .collect();
        hs.into_iter().for_each(|h| h.join().unwrap());
        assert_eq!(*m.lock(), 40_000);
    }
}
