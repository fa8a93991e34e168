//! A fixed-capacity ring buffer: the monitor's memory stays bounded however long it watches.

/// The newest `capacity` values pushed; storage is allocated once, in [`Ring::new`].
#[derive(Debug, Clone)]
pub struct Ring<T> {
    buf: Vec<T>,
    capacity: usize,
    /// Index of the oldest value once the buffer is full.
    head: usize,
}

impl<T> Ring<T> {
    /// An empty ring holding up to `capacity` values (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            buf: Vec::with_capacity(capacity),
            capacity,
            head: 0,
        }
    }

    /// Appends `v`, dropping the oldest value when full.
    pub fn push(&mut self, v: T) {
        if self.buf.len() < self.capacity {
            self.buf.push(v);
        } else {
            self.buf[self.head] = v;
            self.head = (self.head + 1) % self.capacity;
        }
    }

    /// Number of values held.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// The most values it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The values, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &T> + Clone {
        let (newer, older) = self.buf.split_at(self.head);
        older.iter().chain(newer.iter())
    }

    /// The newest value.
    pub fn last(&self) -> Option<&T> {
        if self.buf.is_empty() {
            None
        } else {
            let i = (self.head + self.buf.len() - 1) % self.buf.len();
            self.buf.get(i)
        }
    }

    /// Drops every value (keeps the storage).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.head = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::Ring;

    #[test]
    fn keeps_the_newest_values_in_order_and_never_grows() {
        let mut r = Ring::new(3);
        assert!(r.is_empty() && r.last().is_none());
        for v in 1..=2 {
            r.push(v);
        }
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [1, 2]);
        for v in 3..=7 {
            r.push(v);
        }
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [5, 6, 7]);
        assert_eq!(r.last(), Some(&7));
        assert_eq!((r.len(), r.capacity()), (3, 3));
        r.clear();
        assert!(r.is_empty());
        r.push(9);
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [9]);
    }
}
