"""Tools around the project: the arm's muscle length ranges, a remote GPU runner."""
