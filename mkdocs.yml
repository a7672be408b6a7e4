site_name: cartpole-mj
site_description: Energy-based cart-pole control validated on MuJoCo and run unchanged on a real rig
strict: true
docs_dir: docs
site_dir: site
# raw HTML <img src="../figures/..."> in the pages is not rewritten: keep page URLs = file paths
use_directory_urls: false
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  # docs/index.md includes the README's introduction and Quickstart (section `intro`): one text, no drift
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
extra_css:
  - stylesheets/extra.css
extra_javascript:
  - javascripts/table-code.js
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide:
      - Conventions and architecture: guide/architecture.md
      - Plant defaults: guide/plant.md
      - Implicit scheme: guide/implicit.md
      - Thesis experiments: guide/experiments.md
      - Rerun viewer and web viewer: guide/viewer.md
      - Sweeps: guide/sweeps.md
      - Real rig: guide/rig.md
      - dm_control: guide/dmc.md
      - Gymnasium environment: guide/gymnasium.md
      - Results as DataFrames: guide/dataframes.md
      - Documentation site: guide/docs.md
  - Design notes:
      - One code path (engines): notes/engine.md
      - One compiled control period: notes/compiled.md
      - Validation schema and plant files: notes/schema.md
      - Robust handover (basin selector, adaptive target): notes/robust.md
      - Handover under noise (state estimate, derived margins): notes/handover.md
      - Plant realism (dry friction, rod, PI loop, delays, replay): notes/realism.md
      - Rig findings (dry friction vs the thesis rig, limit cycles): notes/rig_findings.md
      - System identification (identify, excite): notes/sysid.md
      - Hardening (resume, workers, emulator, streaming): notes/hardening.md
      - Fast swing-up (swing-up laws by name, energy pumping): notes/fast_swingup.md
      - Optimal-control swing-up (iLQR + TVLQR): notes/optimal_swingup.md
  - Results:
      - Measured results: results/index.md
      - Implicit scheme (chapters 5-6): results/implicit.md
      - Thesis experiments: results/experiments.md
      - Sweeps: results/sweeps.md
      - Performance (start-up, writing, benchmarks): results/performance.md
      - Realistic and harsh envelopes: results/envelopes.md
      - Real rig: results/rig.md
      - dm_control: results/dmc.md
      - Energy pumping within limits: results/energy_pumping.md
      - Optimal swing-up per plant (realistic envelope): results/optimal_realistic.md
  - API:
      - Validation (layer 0): api/schema.md
      - Core records (layer 1): api/core.md
      - Laws (layer 2): api/controllers.md
      - Blocks (layer 3): api/blocks.md
      - Plants (layer 4): api/plant.md
      - Design (layer 5): api/design.md
      - Simulation (layer 6): api/simulation.md
      - Analysis (layer 7): api/analysis.md
      - Composition (layer 8): api/compose.md
      - Viewer (layer 9): api/viz.md
      - Applications (layer 10): api/applications.md
      - Public face: api/results.md
