//! Tasks: sub-tasks, goal placement on furniture, the long-horizon loop.
