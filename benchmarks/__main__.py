"""`make bench`: every benchmark of the project, printed figure by figure with its baseline."""

import importlib
import sys

MODULES = (
    "bench_model",
    "bench_discrete",
    "bench_mpc",
    "bench_sweep",
    "bench_validity",
    "bench_validate",
)


def main(argv=None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or MODULES
    for name in names:
        try:
            mod = importlib.import_module(f"benchmarks.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"benchmarks.{name}":
                print(f"== {name}: not present ==")
                continue
            raise
        mod.run()
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
