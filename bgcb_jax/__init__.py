"""bgcb_jax: the basal-ganglia–cerebellum integration model training a MuJoCo-MJX arm."""

from bgcb_jax import threefry_cpu

threefry_cpu.install()
