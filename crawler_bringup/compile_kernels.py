"""Compile every numba kernel of the stack once, into numba's cache beside the installed sources, so that the
first start of each node does not compile (about 1-3 min of CPU on 2 cores when the emulator, the walking layer
and the odometry compile at the same time in a fresh install). `make demo` / `make test` run it right after the
install; run it yourself after `pip install .`: ``python -m crawler_bringup.compile_kernels``."""
import time


def main() -> int:
    t0 = time.monotonic()
    from crawler_hw_sim.emulator import Emulator
    from crawler_odometry.estimator import compile_kernels as compile_odometry
    from crawler_walking.controller import compile_kernels as compile_walking
    compile_walking()
    compile_odometry()
    emu = Emulator(terrain={'type': 'flat'})     # the description kernels the emulator calls
    try:
        emu.reset()
        for _ in range(3):
            emu.step()
    finally:
        emu.close()
    print(f'compile_kernels: numba kernels compiled or loaded from the cache in {time.monotonic() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
