"""The step kernel, by stage: ``columns`` (the metric columns and their names), ``sense``,
``decide`` (the controller's decision and the in-kernel policy stage), ``measure``, ``step`` (one
step of one row) and ``rollout`` (the one block loop, and the Python entry points ``advance``,
``step``, ``run_block``); ``specialise`` binds a controller's functions into them. docs/architecture.md."""
