"""The ``lander`` command: one module per subcommand, the only layer above dashboards/."""
