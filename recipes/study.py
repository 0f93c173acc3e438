"""A recipe's runs over models and seeds: train or resume each, then fly its plan (the driver is
:mod:`torchrl_vaenav.study`; ``python recipes/study.py --help`` lists its words).

    python recipes/study.py recipe=spread seeds=0,1,2
"""

from torchrl_vaenav.study import main

if __name__ == "__main__":
    raise SystemExit(main())
