# Ch.6 on any RSS folder (docs/formats_rss.md): python -m experiments.pslp configs/pslp/rss.yaml --set data.rss.folder=DIR
name: rss
data:
  rss: {folder: rss_folder}
