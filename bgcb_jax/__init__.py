"""bgcb_jax: the basal-ganglia–cerebellum integration model training a MuJoCo-MJX arm."""
