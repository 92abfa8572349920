//! sol-datasets: placeholder, filled in by its issue.
