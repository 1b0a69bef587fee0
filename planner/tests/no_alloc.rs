//! The search loop allocates nothing: every buffer is reserved by
//! `Search::prepare`, and `Search::run` must not touch the allocator. A
//! counting global allocator proves it on instances where both the dive and
//! the A* do real work.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use planner::generate::{RandomParams, random};
use planner::scenario::{MissionSource, build};
use planner::search::relax::relax;
use planner::search::{Limits, Search};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Counts only the allocations of the thread under test: the test
    /// harness allocates on its own threads at any time.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

fn set_counting(on: bool) {
    COUNTING.with(|c| c.set(on));
}
/// Tests run on several threads; only one may count at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during_run(seed: u64, uavs: usize, limits: Limits) -> (usize, u64) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let p = RandomParams {
        seed,
        uavs,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "random".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    let tables = relax(&scn);
    let mut search = Search::default();
    search.prepare(&scn, &tables, &limits);
    ALLOCS.store(0, Ordering::SeqCst);
    set_counting(true);
    let r = search.run(&scn, &tables, &limits);
    set_counting(false);
    (ALLOCS.load(Ordering::SeqCst), r.expanded)
}

#[test]
fn dive_and_astar_allocate_nothing() {
    // No dive: the A* does all the work, to optimality.
    let limits = Limits {
        dive_steps: 0,
        ..Limits::default()
    };
    let (allocs, expanded) = allocations_during_run(3, 6, limits);
    assert!(
        expanded > 100,
        "the A* must do real work, expanded {expanded}"
    );
    assert_eq!(allocs, 0, "allocations inside Search::run");
    // Dive only, with a generous step budget.
    let (allocs, expanded) = allocations_during_run(3, 6, Limits::default());
    assert!(expanded > 100, "expanded {expanded}");
    assert_eq!(allocs, 0);
}

#[test]
fn running_out_of_nodes_allocates_nothing() {
    // A congested fleet with a tiny arena: the budget runs out mid-search.
    let limits = Limits {
        max_nodes: 500,
        dive_steps: 50,
        ..Limits::default()
    };
    let (allocs, expanded) = allocations_during_run(1, 16, limits);
    assert!(expanded >= 500, "expanded {expanded}");
    assert_eq!(allocs, 0);
}

#[test]
fn the_counter_counts() {
    // Guard against a test that cannot fail: an allocation is seen.
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    ALLOCS.store(0, Ordering::SeqCst);
    set_counting(true);
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(10));
    set_counting(false);
    drop(v);
    assert!(ALLOCS.load(Ordering::SeqCst) >= 1);
}

#[test]
fn running_out_of_time_allocates_nothing() {
    // A congested fleet and a clock that expires mid-A*.
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let p = RandomParams {
        seed: 1,
        uavs: 16,
        ..RandomParams::default()
    };
    let file = random(&p).expect("generates");
    let scn = build(&file, "random".as_ref(), MissionSource::Memory(&[]), "r").expect("valid");
    let tables = relax(&scn);
    let limits = Limits {
        dive_steps: 50,
        ..Limits::default()
    };
    let mut search = Search::default();
    search.prepare(&scn, &tables, &limits);
    let mut asked = 0u32;
    let mut clock = || {
        asked += 1;
        asked >= 200
    };
    ALLOCS.store(0, Ordering::SeqCst);
    set_counting(true);
    let r = search.run_until(&scn, &tables, &limits, &mut clock);
    set_counting(false);
    assert!(r.timed_out && !r.complete);
    assert!(r.expanded >= 200, "expanded {}", r.expanded);
    assert_eq!(ALLOCS.load(Ordering::SeqCst), 0);
}
