//! sol-messages: placeholder, filled in by its issue.
