//! A fork-join for short, repeated calls: the calling thread works on the parts itself while
//! helper threads join it.
//!
//! A vector step of a thousand environments is about a hundred microseconds, called back to
//! back. Handing it to rayon from a thread outside its pool (Python's) injects a job, wakes
//! the workers, and puts the caller to sleep until they are done, then wakes it: tens of
//! microseconds per call, a fifth of the work. Here the caller publishes the call and starts
//! on its parts at once; helpers spin for a short while after each call (so back-to-back
//! calls find them awake) and then sleep. The parts are split into one segment per thread
//! (`Job`): each thread keeps its own from call to call, and a helper that comes late finds
//! its segment shorter instead of holding up the end. A second call made while one is
//! running (from another thread) runs its parts on its own thread, and so does every call in
//! a child process forked after the pool started (it has no helpers, and it never takes the
//! pool's lock, which a helper of the parent may have held at the fork).

use std::any::Any;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// How long a helper spins for the next call before it sleeps.
const SPIN: Duration = Duration::from_micros(100);

/// Most threads of one call (segments of its parts).
pub(crate) const MAX_THREADS: usize = 64;

/// One call: its parts, in one contiguous segment per thread. A thread takes the parts of
/// its own segment from the front, then those of the others from the back: when the threads
/// keep pace, each keeps the same parts from call to call (the same environments stay in
/// the same core's cache), and a thread that comes late only finds its segment shorter.
struct Job {
    /// The caller's closure; it outlives the job (the caller waits for every helper in it).
    f: *const (dyn Fn(usize) + Sync),
    segments: usize,
    /// Each segment's `(front, back)` part indices, packed (`front << 32 | back`): its
    /// parts left are `front..back`.
    ends: [AtomicU64; MAX_THREADS],
    /// Helpers that joined (at most `segments - 1`; the caller is thread 0) and helpers
    /// still inside.
    joined: AtomicUsize,
    inside: AtomicUsize,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

impl Job {
    fn new(f: *const (dyn Fn(usize) + Sync), threads: usize, parts: usize) -> Self {
        // A segment's two ends are packed in 32 bits each.
        assert!(parts <= u32::MAX as usize, "pool: {parts} parts");
        let segments = threads.min(parts).clamp(1, MAX_THREADS);
        let ends = std::array::from_fn(|s| {
            let (a, b) = if s < segments {
                (s * parts / segments, (s + 1) * parts / segments)
            } else {
                (0, 0)
            };
            AtomicU64::new(((a as u64) << 32) | b as u64)
        });
        Self {
            f,
            segments,
            ends,
            joined: AtomicUsize::new(0),
            inside: AtomicUsize::new(0),
            panic: Mutex::new(None),
        }
    }

    /// A part of segment `s`, from its front or its back.
    fn take(&self, s: usize, front: bool) -> Option<usize> {
        let e = &self.ends[s];
        let mut v = e.load(Ordering::Relaxed);
        loop {
            let (a, b) = (v >> 32, v & 0xffff_ffff);
            if a >= b {
                return None;
            }
            let (next, part) = if front {
                (((a + 1) << 32) | b, a)
            } else {
                ((a << 32) | (b - 1), b - 1)
            };
            match e.compare_exchange_weak(v, next, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => return Some(part as usize),
                Err(now) => v = now,
            }
        }
    }

    /// The next part for thread `me`: its own segment's front, else another's back.
    fn claim(&self, me: usize) -> Option<usize> {
        self.take(me, true)
            .or_else(|| (1..self.segments).find_map(|k| self.take((me + k) % self.segments, false)))
    }

    /// Take parts until none is left; a panic is kept for the caller and stops the call.
    fn work(&self, me: usize) {
        // SAFETY: the caller keeps `f` alive until no thread is inside the job.
        let f = unsafe { &*self.f };
        let run = catch_unwind(AssertUnwindSafe(|| {
            while let Some(i) = self.claim(me) {
                f(i);
            }
        }));
        if let Err(p) = run {
            // Nobody takes a part after a panic.
            for e in &self.ends[..self.segments] {
                e.store(0, Ordering::Relaxed);
            }
            lock(&self.panic).get_or_insert(p);
        }
    }
}

struct State {
    epoch: u64,
    job: Option<*const Job>,
    sleeping: usize,
    helpers: usize,
}

// SAFETY: the raw pointers are only dereferenced under the protocol of `run` (the job lives
// until its caller has seen every helper leave it).
unsafe impl Send for State {}

struct Pool {
    /// The process that started the pool (a forked child's calls do not use it).
    pid: u32,
    state: Mutex<State>,
    wake: Condvar,
    /// `state.epoch`, read without the lock by spinning helpers.
    epoch: AtomicU64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn pool() -> &'static Pool {
    static POOL: OnceLock<Pool> = OnceLock::new();
    POOL.get_or_init(|| Pool {
        pid: std::process::id(),
        state: Mutex::new(State {
            epoch: 0,
            job: None,
            sleeping: 0,
            helpers: 0,
        }),
        wake: Condvar::new(),
        epoch: AtomicU64::new(0),
    })
}

impl Pool {
    fn helper(&'static self, mut seen: u64) {
        loop {
            let t0 = Instant::now();
            let mut spins = 0u32;
            while self.epoch.load(Ordering::Acquire) == seen {
                std::hint::spin_loop();
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(64) && t0.elapsed() >= SPIN {
                    break;
                }
            }
            let mut st = lock(&self.state);
            while st.epoch == seen {
                st.sleeping += 1;
                st = self.wake.wait(st).unwrap_or_else(|p| p.into_inner());
                st.sleeping -= 1;
            }
            seen = st.epoch;
            let Some(job) = st.job else { continue };
            // SAFETY: the job is published, so its caller is waiting for it; entering under
            // the lock means the caller sees this helper before it retracts the job.
            let job = unsafe { &*job };
            let me = job.joined.fetch_add(1, Ordering::Relaxed) + 1;
            if me >= job.segments {
                continue;
            }
            job.inside.fetch_add(1, Ordering::Relaxed);
            drop(st);
            job.work(me);
            job.inside.fetch_sub(1, Ordering::Release);
        }
    }
}

/// Run `f(i)` once for every `i` in `0..parts`, on the calling thread and up to `threads - 1`
/// helpers (at most [`MAX_THREADS`] in all); returns when every part is done. A panic in `f`
/// is raised again here, after every part has stopped.
pub fn run(threads: usize, parts: usize, f: &(dyn Fn(usize) + Sync)) {
    if threads <= 1 || parts <= 1 {
        (0..parts).for_each(f);
        return;
    }
    let pool = pool();
    if std::process::id() != pool.pid {
        (0..parts).for_each(f);
        return;
    }
    // SAFETY: only the lifetime is erased; the job (and so `f`) is not used after this
    // function returns, which it does only once no helper is inside the job.
    let erased: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(f) };
    let job = Job::new(erased, threads, parts);
    {
        let mut st = lock(&pool.state);
        if st.job.is_some() {
            // Another thread's call is running: do this one here.
            drop(st);
            (0..parts).for_each(f);
            return;
        }
        // Start the helpers this call may use (a failure to start one leaves fewer: the
        // parts are done all the same).
        while st.helpers < job.segments - 1 {
            let seen = st.epoch;
            let started = std::thread::Builder::new()
                .name("diffsim-step".into())
                .spawn(move || pool.helper(seen));
            if started.is_err() {
                break;
            }
            st.helpers += 1;
        }
        st.job = Some(&job);
        st.epoch += 1;
        pool.epoch.store(st.epoch, Ordering::Release);
        if st.sleeping > 0 {
            pool.wake.notify_all();
        }
    }
    job.work(0);
    lock(&pool.state).job = None;
    let mut spins = 0u32;
    while job.inside.load(Ordering::Acquire) != 0 {
        spins = spins.wrapping_add(1);
        if spins < 1 << 12 {
            std::hint::spin_loop();
        } else {
            // A helper descheduled in a part (a loaded machine): let it run.
            std::thread::yield_now();
        }
    }
    let panic = lock(&job.panic).take();
    if let Some(p) = panic {
        resume_unwind(p);
    }
}

/// [`run`] over the items of `items`: `f(i, &mut items[i])` once for each.
pub fn for_each_mut<T: Send>(threads: usize, items: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
    struct Items<T>(*mut T);
    // SAFETY: each index is handed to exactly one thread, so the items are borrowed apart.
    unsafe impl<T: Send> Sync for Items<T> {}
    let base = Items(items.as_mut_ptr());
    let base = &base;
    run(threads, items.len(), &|i| {
        // SAFETY: `i < items.len()`, taken once.
        f(i, unsafe { &mut *base.0.add(i) })
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_part_runs_once_on_any_number_of_threads() {
        for threads in [1, 2, 3, 8] {
            for parts in [0, 1, 2, 7, 64] {
                let mut hits = vec![0u32; parts];
                for _ in 0..50 {
                    for_each_mut(threads, &mut hits, |i, h| {
                        assert!(i < parts);
                        *h += 1;
                    });
                }
                assert!(hits.iter().all(|&h| h == 50), "{threads} {parts}: {hits:?}");
            }
        }
    }

    #[test]
    fn calls_from_several_threads_at_once_each_finish() {
        std::thread::scope(|s| {
            for t in 0..4 {
                s.spawn(move || {
                    for _ in 0..200 {
                        let mut v = vec![0u64; 16];
                        for_each_mut(2, &mut v, |i, x| *x = (i * t) as u64);
                        assert!(v.iter().enumerate().all(|(i, &x)| x == (i * t) as u64));
                    }
                });
            }
        });
    }

    #[test]
    fn a_panic_in_a_part_reaches_the_caller_after_every_part_stopped() {
        let done = AtomicUsize::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            run(2, 32, &|i| {
                if i == 5 {
                    panic!("part 5");
                }
                done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        let msg = r.unwrap_err();
        assert_eq!(msg.downcast_ref::<&str>(), Some(&"part 5"));
        // The pool still works afterwards.
        let mut v = vec![0u8; 8];
        for_each_mut(2, &mut v, |_, x| *x = 1);
        assert!(v.iter().all(|&x| x == 1));
    }
}
