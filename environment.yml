# Conda environment for coalesce_lite. It names the same dependencies as
# pyproject.toml (tests/test_packaging.py fails when the two drift apart) and
# installs the two local packages, coalesce_lite and data_gen, through pip.
#   conda env create -f environment.yml && conda activate coalesce-lite
name: coalesce-lite
channels:
  - pytorch
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - numpy>=1.26
  - scipy>=1.11
  - trimesh>=4.0
  - manifold3d>=3.0
  - rtree>=1.0
  - networkx>=3.0
  - scikit-image>=0.22
  - matplotlib>=3.8
  - pillow>=10
  - pyvista>=0.43
  - vtk>=9.3
  - tqdm>=4.66
  - pytorch>=2.1
  # development and course tools (the pyproject "dev" extra)
  - pytest>=8
  - nbval>=0.11
  - hypothesis>=6.90
  - pyyaml>=6
  - jupyterlab>=4
  - ipykernel>=6
  - ipywidgets>=8
  - nbconvert>=7
  - nbformat>=5
  - pip:
      - -e .[dev]
