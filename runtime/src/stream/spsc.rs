//! An owned, thread-safe split of `heapless::spsc::Queue`: capacity fixed at compile time.
//!
//! `heapless` splits a queue into a `Producer`/`Consumer` that borrow it; here the queue lives
//! on the heap behind an `Arc` that both ends hold, so the ends are `'static` and can move to
//! different threads. Enqueue and dequeue are wait-free, never allocate and never block; a
//! full queue hands the item back.

use std::sync::Arc;

use heapless::spsc::{Consumer, Producer, Queue};

/// Owner of the heap-allocated queue; frees it when the last end is dropped.
struct QueueBox<T, const N: usize> {
    ptr: *mut Queue<T, N>,
}

// SAFETY: the queue is only reached through one `Producer` and one `Consumer`, which
// heapless declares `Send` for `T: Send`; the box itself only frees the queue on drop, after
// both ends (which hold the `Arc`) are gone.
unsafe impl<T: Send, const N: usize> Send for QueueBox<T, N> {}
// SAFETY: as above; `QueueBox` exposes no access to the queue through `&self`.
unsafe impl<T: Send, const N: usize> Sync for QueueBox<T, N> {}

impl<T, const N: usize> Drop for QueueBox<T, N> {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from `Box::into_raw` in `channel` and is freed only here, once:
        // this runs when the last `Arc<QueueBox>` is dropped, i.e. after both ends.
        drop(unsafe { Box::from_raw(self.ptr) });
    }
}

/// The sending end of a [`channel`].
pub struct Sender<T: 'static, const N: usize> {
    // Declared before `_owner`: dropped while the queue is still alive.
    inner: Producer<'static, T>,
    _owner: Arc<QueueBox<T, N>>,
}

/// The receiving end of a [`channel`].
pub struct Receiver<T: 'static, const N: usize> {
    inner: Consumer<'static, T>,
    _owner: Arc<QueueBox<T, N>>,
}

impl<T: 'static, const N: usize> std::fmt::Debug for Sender<T, N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sender")
            .field("len", &self.inner.len())
            .finish()
    }
}

impl<T: 'static, const N: usize> std::fmt::Debug for Receiver<T, N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Receiver")
            .field("len", &self.inner.len())
            .finish()
    }
}

/// A single-producer single-consumer queue holding at most `N - 1` items (heapless' rule).
///
/// Allocates the queue once, here; sending and receiving never allocate.
pub fn channel<T: Send + 'static, const N: usize>() -> (Sender<T, N>, Receiver<T, N>) {
    let ptr = Box::into_raw(Box::new(Queue::<T, N>::new()));
    // SAFETY: `ptr` is a unique, live heap allocation; it stays at this address until
    // `QueueBox::drop`, which runs only after both ends (each holding the `Arc`) are dropped,
    // so the `'static` borrows never outlive the queue. `split` is called once.
    let (p, c) = unsafe { (*ptr).split() };
    let owner = Arc::new(QueueBox { ptr });
    (
        Sender {
            inner: p,
            _owner: Arc::clone(&owner),
        },
        Receiver {
            inner: c,
            _owner: owner,
        },
    )
}

impl<T: 'static, const N: usize> Sender<T, N> {
    /// Enqueues `item`; when the queue is full, hands it back as `Err(item)`.
    #[inline]
    pub fn send(&mut self, item: T) -> Result<(), T> {
        self.inner.enqueue(item)
    }

    /// Items now queued (a snapshot; the other end may change it).
    #[inline]
    pub fn len(&self) -> usize {
        self.inner.len()
    }

    /// Whether nothing is queued now.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// Whether the queue is full now.
    #[inline]
    pub fn is_full(&self) -> bool {
        !self.inner.ready()
    }

    /// Most items the queue holds (`N - 1`).
    #[inline]
    pub fn capacity(&self) -> usize {
        self.inner.capacity()
    }
}

impl<T: 'static, const N: usize> Receiver<T, N> {
    /// Dequeues the oldest item, or `None` when empty.
    #[inline]
    pub fn recv(&mut self) -> Option<T> {
        self.inner.dequeue()
    }

    /// The oldest item without removing it.
    #[inline]
    pub fn peek(&self) -> Option<&T> {
        self.inner.peek()
    }

    /// Items now queued (a snapshot; the other end may change it).
    #[inline]
    pub fn len(&self) -> usize {
        self.inner.len()
    }

    /// Whether nothing is queued now.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// Most items the queue holds (`N - 1`).
    #[inline]
    pub fn capacity(&self) -> usize {
        self.inner.capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_queue_hands_the_item_back_and_empty_queue_yields_none() {
        let (mut tx, mut rx) = channel::<u32, 4>();
        assert_eq!(tx.capacity(), 3);
        assert!(rx.recv().is_none());
        for i in 0..3 {
            assert_eq!(tx.send(i), Ok(()));
        }
        assert!(tx.is_full());
        assert_eq!(tx.send(99), Err(99));
        assert_eq!(rx.peek(), Some(&0));
        assert_eq!(rx.recv(), Some(0));
        assert_eq!(tx.send(3), Ok(()));
        assert_eq!(
            (rx.recv(), rx.recv(), rx.recv(), rx.recv()),
            (Some(1), Some(2), Some(3), None)
        );
    }

    #[test]
    fn ends_work_across_threads_and_items_left_queued_are_dropped() {
        let (mut tx, mut rx) = channel::<Box<u64>, 8>();
        let h = std::thread::spawn(move || {
            let mut sent = 0u64;
            while sent < 1000 {
                match tx.send(Box::new(sent)) {
                    Ok(()) => sent += 1,
                    Err(_) => std::thread::yield_now(),
                }
            }
            tx
        });
        let mut next = 0u64;
        while next < 1000 {
            if let Some(v) = rx.recv() {
                assert_eq!(*v, next);
                next += 1;
            }
        }
        let mut tx = h.join().expect("producer thread");
        tx.send(Box::new(5)).expect("room");
        drop(rx);
        drop(tx); // frees the queue and the queued box (checked by Miri/ASan, not here)
    }
}
