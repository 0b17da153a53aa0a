# The software of every rule: qdlib with the versions pinned in requirements.lock. `make run`
# installs it into .venv, the supported way (no conda on the CI machines: untested there).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -c ../../requirements.lock
      - -e ../..
