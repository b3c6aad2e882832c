# Default parameters of the dcreact_ros nodes (standard ros__parameters form, one block per node).
