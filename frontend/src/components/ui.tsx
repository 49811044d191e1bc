/** Small form controls sized for touch (>= 44 px), labelled for screen readers and tests. */
import { useId, useState, type ReactNode } from 'react';
import { ANGLE_LABELS, ANGLE_UNITS, LENGTH_LABELS, LENGTH_UNITS, parseNumber, type AngleUnit, type LengthUnit } from '../lib/units';
import type { Vec3Text } from '../state/wizard';

export function TextField(props: {
  label: string;
  value: string;
  onChange: (v: string) => void;
  testid?: string;
  numeric?: boolean;
  hint?: string;
  disabled?: boolean;
  placeholder?: string;
  invalid?: boolean;
  width?: string;
}) {
  const id = useId();
  const bad = props.invalid ?? (props.numeric && props.value.trim() !== '' && parseNumber(props.value) === null);
  return (
    <label className="field" htmlFor={id} style={props.width ? { width: props.width } : undefined}>
      <span className="lbl">{props.label}</span>
      <input
        id={id}
        type="text"
        inputMode={props.numeric ? 'decimal' : undefined}
        value={props.value}
        placeholder={props.placeholder}
        disabled={props.disabled}
        aria-invalid={bad ? 'true' : undefined}
        data-testid={props.testid}
        onChange={(e) => props.onChange(e.target.value)}
        autoComplete="off"
      />
      {props.hint && <span className="hint">{props.hint}</span>}
    </label>
  );
}

export function Vec3Field(props: {
  label: string;
  value: Vec3Text;
  onChange: (v: Vec3Text) => void;
  testid: string;
  disabled?: boolean;
  axes?: [string, string, string];
}) {
  const axes = props.axes ?? ['x', 'y', 'z'];
  return (
    <fieldset className="fieldset" data-testid={props.testid} disabled={props.disabled}>
      <legend>{props.label}</legend>
      <div className="vec3">
        {axes.map((a, i) => {
          const v = props.value[i];
          const bad = v.trim() !== '' && parseNumber(v) === null;
          return (
            <input
              key={a}
              type="text"
              inputMode="decimal"
              aria-label={`${props.label} ${a}`}
              placeholder={a}
              value={v}
              aria-invalid={bad ? 'true' : undefined}
              data-testid={`${props.testid}-${a}`}
              onChange={(e) => {
                const next = [...props.value] as Vec3Text;
                next[i] = e.target.value;
                props.onChange(next);
              }}
              onPaste={(e) => {
                // Pasting "x y z" (or "x, y, z") into one box fills all three.
                const text = e.clipboardData.getData('text');
                const parts = text.trim().split(/[\s;,]+|\t/).filter(Boolean);
                if (parts.length === 3 && parts.every((p) => parseNumber(p) !== null)) {
                  e.preventDefault();
                  props.onChange([parts[0], parts[1], parts[2]]);
                }
              }}
              autoComplete="off"
            />
          );
        })}
      </div>
    </fieldset>
  );
}

export function LengthUnitSelect(props: {
  label?: string;
  value: LengthUnit | '';
  onChange: (u: LengthUnit) => void;
  testid: string;
  allowEmpty?: boolean;
  disabled?: boolean;
  /** Numbers are typed in this unit: a switch keeps them and offers to convert them instead. */
  onConvert?: (from: LengthUnit, to: LengthUnit) => void;
}) {
  const id = useId();
  const [kept, setKept] = useState<{ from: LengthUnit; to: LengthUnit } | null>(null);
  return (
    <label className="field" htmlFor={id}>
      <span className="lbl">{props.label ?? 'Unit'}</span>
      <select
        id={id}
        value={props.value}
        data-testid={props.testid}
        disabled={props.disabled}
        aria-invalid={props.value === '' ? 'true' : undefined}
        onChange={(e) => {
          const to = e.target.value as LengthUnit;
          setKept(props.onConvert && props.value !== '' && to !== props.value ? { from: props.value, to } : null);
          props.onChange(to);
        }}
      >
        {(props.allowEmpty || props.value === '') && <option value="">— choose the unit —</option>}
        {LENGTH_UNITS.map((u) => (
          <option key={u} value={u}>{LENGTH_LABELS[u]}</option>
        ))}
      </select>
      {kept && kept.to === props.value && <UnitKept from={kept.from} to={kept.to} testid={props.testid} onConvert={() => { props.onConvert?.(kept.from, kept.to); setKept(null); }} />}
    </label>
  );
}

/** After a unit switch: the numbers were kept (read in the new unit); a tap converts them. */
function UnitKept(props: { from: string; to: string; testid: string; onConvert: () => void }) {
  return (
    <span className="hint" data-testid={`${props.testid}-kept`}>
      The numbers are kept, now read in {props.to}.{' '}
      <button type="button" className="btn small" data-testid={`${props.testid}-convert`} onClick={(e) => { e.preventDefault(); props.onConvert(); }}>
        Convert them from {props.from} to {props.to}
      </button>
    </span>
  );
}

export function AngleUnitSelect(props: { value: AngleUnit; onChange: (u: AngleUnit) => void; testid: string; disabled?: boolean; onConvert?: (from: AngleUnit, to: AngleUnit) => void }) {
  const id = useId();
  const [kept, setKept] = useState<{ from: AngleUnit; to: AngleUnit } | null>(null);
  return (
    <label className="field" htmlFor={id}>
      <span className="lbl">Angle unit</span>
      <select id={id} value={props.value} data-testid={props.testid} disabled={props.disabled} onChange={(e) => {
        const to = e.target.value as AngleUnit;
        setKept(props.onConvert && to !== props.value ? { from: props.value, to } : null);
        props.onChange(to);
      }}>
        {ANGLE_UNITS.map((u) => (
          <option key={u} value={u}>{ANGLE_LABELS[u]}</option>
        ))}
      </select>
      {kept && kept.to === props.value && <UnitKept from={kept.from} to={kept.to} testid={props.testid} onConvert={() => { props.onConvert?.(kept.from, kept.to); setKept(null); }} />}
    </label>
  );
}

export function Segmented<T extends string>(props: {
  label: string;
  value: T;
  options: { value: T; label: string }[];
  onChange: (v: T) => void;
  testid: string;
  disabled?: boolean;
}) {
  return (
    <div className="segmented" role="group" aria-label={props.label} data-testid={props.testid}>
      {props.options.map((o) => (
        <button
          key={o.value}
          type="button"
          aria-pressed={props.value === o.value}
          disabled={props.disabled}
          data-testid={`${props.testid}-${o.value}`}
          onClick={() => props.onChange(o.value)}
        >
          {o.label}
        </button>
      ))}
    </div>
  );
}

export function FileButton(props: {
  label: string;
  accept?: string;
  onFiles: (files: File[]) => void;
  testid: string;
  multiple?: boolean;
  disabled?: boolean;
  primary?: boolean;
}) {
  return (
    <span className={`btn file-btn${props.primary ? ' primary' : ''}`} aria-disabled={props.disabled ? 'true' : undefined}>
      {props.label}
      <input
        type="file"
        accept={props.accept}
        multiple={props.multiple}
        disabled={props.disabled}
        aria-label={props.label}
        data-testid={props.testid}
        onChange={(e) => {
          const files = Array.from(e.target.files ?? []);
          e.target.value = '';
          if (files.length) props.onFiles(files);
        }}
      />
    </span>
  );
}

export function Msg(props: { kind: 'error' | 'warn' | 'ok' | 'info'; children: ReactNode; testid?: string }) {
  return (
    <div className={`msg ${props.kind}`} role={props.kind === 'error' ? 'alert' : 'status'} data-testid={props.testid}>
      {props.children}
    </div>
  );
}

export function Badge(props: { kind: 'ok' | 'bad' | 'warn' | 'none'; children: ReactNode; testid?: string }) {
  return <span className={`badge ${props.kind}`} data-testid={props.testid}>{props.children}</span>;
}

export function MissingList(props: { items: string[]; testid?: string }) {
  if (!props.items.length) return null;
  return (
    <ul className="missing" data-testid={props.testid}>
      {props.items.map((m) => <li key={m}>{m}</li>)}
    </ul>
  );
}

export function Card(props: { title?: ReactNode; children: ReactNode; testid?: string; actions?: ReactNode }) {
  return (
    <section className="card" data-testid={props.testid} aria-label={typeof props.title === 'string' ? props.title : undefined}>
      {(props.title || props.actions) && (
        <div className="row" style={{ alignItems: 'center', marginBottom: '0.4rem' }}>
          {props.title && <h2 style={{ margin: 0 }}>{props.title}</h2>}
          <span className="spacer" />
          {props.actions}
        </div>
      )}
      {props.children}
    </section>
  );
}
