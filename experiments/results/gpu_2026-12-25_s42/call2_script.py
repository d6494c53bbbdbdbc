# ruff: noqa  (kept exactly as run)
# Call 2 of session 42 (H100), written inline on the device machine as /tmp/d.py and run as
#   source experiments/bench/gpu_setup.sh; timeout 300 python3 /tmp/d.py
# One jitted solve_batch per Python call: the compile times are real, the per-call times are
# bounded by host dispatch (see README.md).
import time, sys, jax, jax.numpy as jnp
from viploco.env import spd_solve as s
for n in [4, 8, 12, 18]:
  for up in [False, True]:
    k1,k2=jax.random.split(jax.random.key(0))
    a=jax.random.normal(k1,(4096,n,n)); h=a@a.transpose(0,2,1)+n*jnp.eye(n); g=jax.random.normal(k2,(4096,n))
    f=jax.jit(lambda h,g: s.solve_batch(h,g,use_pallas=up))
    t=time.time(); c=f.lower(h,g).compile(); tc=time.time()-t
    x=c(h,g).block_until_ready(); t=time.time()
    for _ in range(50): x=c(h,g)
    x.block_until_ready(); print(n, 'pallas' if up else 'xla', 'compile %.1fs'%tc, 'us %.1f'%((time.time()-t)/50*1e6), float(jnp.abs(jnp.einsum('bij,bj->bi',h,x)-g).max()), flush=True)
