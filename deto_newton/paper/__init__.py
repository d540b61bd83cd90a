"""`deto paper`: every optimisation and cross-evaluation of the paper's Section 3 as one
sweep, and a report that sets the results beside the paper's numbers and conclusions."""
from .findings import Finding, all_findings
from .plan import PLANS, PaperPlan, paper_tasks
from .report import collect, write_report

__all__ = ["Finding", "PLANS", "PaperPlan", "all_findings", "collect", "paper_tasks", "write_report"]
