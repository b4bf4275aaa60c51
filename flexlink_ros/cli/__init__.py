"""Command line of flexlink_ros (one module per subcommand)."""
