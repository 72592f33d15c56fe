"""python3 -m omnid_train: train one native expert (see omnid_train.train)."""
from .train import main

if __name__ == "__main__":
    main()
