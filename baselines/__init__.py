"""Rule-based and optimal baseline controllers."""
