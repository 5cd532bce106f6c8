"""Speed and memory benchmarks, each measuring its baseline in the same run."""
