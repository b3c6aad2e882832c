"""The paper's studies as runs of the whole node suite (``dcreact run``)."""
