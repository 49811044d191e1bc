/** Calls and document types of the result views: the joint adjustment block of a result, the
 * audit trail of a session, studies (chaincal-study/1) and the chain-design planner. */
import { request } from '../api/client';
import type { components } from '../api/schema';
import type { Mat4 } from '../lib/pose';
import type { Check } from '../state/truth';

type S = components['schemas'];
const enc = encodeURIComponent;

export type Axis6 = [number, number, number, number, number, number];
export const AXES6 = ['rx', 'ry', 'rz', 'tx', 'ty', 'tz'] as const;

export interface Sigmas {
  rotation_deg: number[];
  translation_mm: number[];
}

export interface BudgetGroup {
  group: string;
  kind: string;
  H_ccs_rcs: { sigma: number[]; variance_fraction: number[] };
  H_rcs_ccs?: { sigma: number[]; variance_fraction: number[] };
}

/** One term of `budget.advice.terms`: what cuts it and the sigma without it. */
export interface BudgetAdvice {
  group: string;
  kind: string;
  share_translation: number;
  share_rotation: number;
  action: string;
  sigma_t_mm: number;
  sigma_r_deg: number;
  sigma_t_without_mm: number;
  sigma_r_without_deg: number;
}

export interface Budget {
  axes?: string[];
  units?: string[];
  note?: string;
  groups: BudgetGroup[];
  /** The dominant term and what cuts it (results before the systematic terms: absent). */
  advice?: { dominant?: BudgetAdvice | null; terms?: BudgetAdvice[]; text?: string | null };
}

export interface Outlier {
  kind: string;
  message?: string;
  image?: string;
  plate?: string;
  corner_id?: number;
  nest?: string;
  capture?: number;
  [k: string]: unknown;
}

/** One plate of `result.adjusted.plate_scale` (docs/adjustment.md, "Plate print scale"): factors
 * printed / nominal size, not percent. The backend's ResultDocument model does not declare
 * `adjusted` (extra fields), so this type is kept here rather than generated into api/schema.ts. */
export interface PlateScale {
  /** The factor, e.g. 1.0035 = printed 0.35 % large (the prior when held). */
  estimate: number;
  /** 1 σ of the factor: posterior when estimated, the sigma it is held with otherwise (null: none stated). */
  sigma: number | null;
  /** True when the data estimated it; false: held at `prior`. */
  observable: boolean;
  /** Why a plate is held: "setting", "not observable" or "not significant" (null when estimated). */
  held?: string | null;
  prior: number;
  prior_sigma: number | null;
  source: 'nominal' | 'measured' | string;
  /** The σ the data would have given, estimated or not. */
  sigma_if_estimated: number | null;
  /** Bundle field path, `plate_scale.<plate>` (what a `plates.print_scale` check names). */
  field?: string;
}

/** `result.adjusted` (docs/adjustment.md). When the adjustment failed only `error` is set. */
export interface Adjusted {
  error?: string;
  method?: string;
  H_ccs_rcs?: Mat4;
  H_rcs_ccs?: Mat4;
  sigmas?: { H_ccs_rcs: Sigmas; H_rcs_ccs: Sigmas; frame?: string } & Partial<Sigmas>;
  budget?: Budget;
  outliers?: Outlier[];
  sequential?: { H_ccs_rcs: Mat4; difference_translation_mm?: number; difference_rotation_deg?: number };
  variance_factor?: number;
  redundancy?: number;
  n_observations?: number;
  n_unknowns?: number;
  converged?: boolean;
  covariance?: { H_ccs_rcs?: { order?: string[]; units?: string[]; frame?: string; matrix?: number[][] }; includes_systematic?: boolean; terms?: string[] };
  /** Where the systematic terms' sigmas came from; `defaults_used` names the documented defaults taken. */
  uncertainty_inputs?: { defaults_used?: string[] } | null;
  /** Print scale per plate (absent in results of versions that did not estimate it). */
  plate_scale?: Record<string, PlateScale>;
  /** The adjustment's own checks (`plates.print_scale`); the result's `checks` include them. */
  checks?: Check[];
}

export interface AuditEvent {
  at: string;
  actor: string | null;
  role: string | null;
  via: string | null;
  action: string;
  method: string | null;
  path: string | null;
  status: number | null;
  session_id: number | null;
  detail: Record<string, unknown> | null;
  source: string;
  /** In words: "capture 2 added", "job 5 failed: <message>" (absent from older services' audit rows). */
  what?: string;
  /** The user's or token's name, or "chaincal worker". */
  who?: string;
}

export interface PrecisionRow {
  group: string;
  n: number;
  rms_translation_mm: number | null;
  rms_rotation_deg: number | null;
  max_pair_translation_mm: number | null;
  max_pair_rotation_deg: number | null;
}

export interface Stat4 { mean: number | null; rms: number | null; max: number | null; median: number | null }

export interface AccuracyRow {
  group: string;
  evaluation_set?: string | null;
  n: number;
  n_calibrations?: number;
  n_shots?: number;
  e_perp_cm: Stat4;
  e_px: Stat4;
  n_within_1cm: number;
  within_1cm_percent: number | null;
}

export interface DeviationPoint { calibration: string; x_mm: number; y_mm: number; z_mm: number; rotation_deg?: number }
export interface OffsetPoint { calibration: string; shot: number; dx_px: number; dy_px: number; e_perp_mm?: number; e_px?: number }
export interface Circle { shot: number; depth_mm?: number; offsets_px: Record<string, [number, number][]> }

export interface StudyGroupDoc {
  name: string;
  evaluation_set?: string | null;
  calibrations?: string[];
  deviation_scatter: DeviationPoint[];
  offset_scatter: OffsetPoint[];
  circles: Circle[];
}

export interface StudyDoc {
  format: string;
  id: number;
  name: string;
  description?: string | null;
  created_at?: string;
  groups: StudyGroupDoc[];
  precision_table: PrecisionRow[];
  accuracy_table: AccuracyRow[];
  circle_radii_mm?: number[];
  members?: Record<string, { group: string; session_id: number | null; result_id: number | null }>;
  pending?: { session_id?: number; group?: string; [k: string]: unknown }[];
  evaluation_sessions?: Record<string, number>;
}

export type StudySummary = S['StudySummary'];
export type StudyCreate = S['StudyCreate'];
export type PlanIn = S['PlanIn'];
export type PlanDesignIn = S['PlanDesignIn'];
export type PlanOut = S['PlanOut'];
export type PlanCandidateOut = S['PlanCandidateOut'];

export function viewerUrl(sessionId: string | number): string {
  return `/api/sessions/${enc(String(sessionId))}/viewer/`;
}
export function studyReportUrl(id: number | string): string {
  return `/api/studies/${enc(String(id))}/report.pdf`;
}
export function studyPlotUrl(id: number | string, plot: 'precision' | 'accuracy', fmt: 'svg' | 'png' | 'pdf'): string {
  return `/api/studies/${enc(String(id))}/plots/${plot}.${fmt}`;
}

export const resultsApi = {
  audit: (sessionId: string | number) => request<AuditEvent[]>(`/api/sessions/${enc(String(sessionId))}/audit`),
  studies: () => request<StudySummary[]>('/api/studies'),
  study: (id: number | string) => request<StudyDoc>(`/api/studies/${enc(String(id))}`),
  createStudy: (body: StudyCreate) => request<S['StudyCreated']>('/api/studies', { json: body }),
  deleteStudy: (id: number | string) => request<unknown>(`/api/studies/${enc(String(id))}`, { method: 'DELETE' }),
  plan: (body: PlanIn, signal?: AbortSignal) => request<PlanOut>('/api/plan', { json: body, signal }),
};
