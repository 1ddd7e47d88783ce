"""reports: metrics, statistical tests, figures and HTML/PDF reports from psp results.

Three stages (each a plain function): ``describe.describe(inputs) -> Stats`` (numbers only) →
``structure.structure(stats, inputs) -> tree.Report`` (sections, tables, figures; no markup) →
``render.render_html(report)`` / ``render.render_pdf(report, path)``. ``build.write_report`` runs them
all for a workspace and writes atomically; ``build.write_player_report`` answers one player's question.

Public pieces:
  metrics   mse_se, pearson_r, spearman_rho, pearson_fisher_ci, mse_cluster_ci, pearson_bootstrap_ci,
            cluster_bootstrap, per_group, ndcg_at_k, hit_rate_in_band, ranking_metrics,
            percentile_vs_humans, player_calibration, within_pearson_r, demean_within, gain_share
            (NaN + DegenerateWarning on degenerate input)
  stats     wilcoxon_signed_rank, wilcoxon_paired (statistic, p, rank-biserial effect), benjamini_hochberg,
            paired_frame, paired_bootstrap_within_r
  questions the paper's four questions (Q1 elite percentile, Q2 N_traj vs argmax, Q3 pooled / within-map
            calibration, Q4 prediction on N and the oracle-gain share) -> Answers; to_json() is
            report/questions.json (written by build.write_report beside the report)
  figures   density, raincloud, sweep, synthetic (percentile_by_difficulty, selection_vs_argmax,
            calibration_scatter, ntraj_vs_argmax, calibration_pairs); style.report_style / export_png /
            export_svg / data_uri
  inputs    load_inputs(workspace, run_dir) -> ReportInputs (synthetic, oracle — a diagnostic —, paper split);
            read_predictions, read_synthetic
  render    html.render_html, pdf.render_pdf, browser.Chromium (headless checks and screenshots)
  sample    write_sample_workspace (made-up data in the workspace formats, for tests and screenshots)
"""
