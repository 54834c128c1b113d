"""vtrl: policies on top of frozen representations, their training and evaluation."""
