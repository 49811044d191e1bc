/** Step 2: nest centres in the reference plate (certificate values, or stereo taps on zoomable
 * crops of two or more images), tracker readings of the reflectors in the nests (typed, pasted or
 * imported from a SpatialAnalyzer-style export with the unit chosen explicitly), and the
 * registration residual of each nest against the tolerance. */
import { useEffect, useMemo, useState } from 'react';
import { messageOf } from '../api/client';
import { api } from '../api/service';
import { PointPicker } from '../components/images';
import { Card, FileButton, LengthUnitSelect, Msg, MissingList, Segmented, TextField, Vec3Field } from '../components/ui';
import { matchNames, parsePointExport, type ParseResult } from '../lib/pointcsv';
import { PLATE_COLOURS } from '../lib/plates';
import { convertLength, parseNumber, type LengthUnit } from '../lib/units';
import { useWizard } from '../state/context';
import { certificateMm, stepStatus } from '../state/convert';
import { nestsSync } from '../state/truth';
import { RevisionAction, SyncBadge, asksForRevision } from '../components/truth';
import type { Vec3Text } from '../state/wizard';
import { IMAGE_ACCEPT } from './ChainStep';
import { nestWarnings, ResidualCard } from './NestResiduals';

export function NestsStep() {
  const { state, dispatch, detail, refresh } = useWizard();
  const n = state.nests;
  const ro = state.readOnly;
  const [saving, setSaving] = useState(false);
  const [error, setError] = useState<string | null>(null);
  const [saved, setSaved] = useState<string | null>(null);
  const [anyway, setAnyway] = useState(false);
  const tol = parseNumber(n.toleranceMm) ?? 0.5;
  const sync = nestsSync(state, detail);
  const warnings = nestWarnings(state, tol);

  const save = async () => {
    setError(null);
    setSaved(null);
    setSaving(true);
    try {
      const id = state.sessionId!;
      if (n.mode === 'certificate') {
        const cert = certificateMm(state);
        if (!cert) throw new Error('enter every nest centre in the reference plate');
        await api.putNests(id, { nests: cert, units: 'mm' });
      } else {
        const off = parseNumber(n.stereo.reflectorOffset);
        if (off === null) throw new Error('the reflector offset must be a number (mm)');
        await api.putNestStereo(id, { camera: n.stereo.camera, reflector_offset_mm: off });
        for (const img of n.stereo.images) {
          if (img.image.itemId) continue;
          const nests_px = Object.fromEntries(Object.entries(img.taps).filter(([, p]) => p)) as Record<string, [number, number]>;
          await api.addStereoImage(id, { image_id: Number(img.image.imageId), nests_px, camera: n.stereo.camera, filename: `nests/${img.image.fileName}` });
        }
      }
      if (!n.trackerUnit) throw new Error('choose the unit of the tracker readings');
      const readings = n.names.map((name) => {
        const v = n.tracker[name].map((t) => parseNumber(t));
        if (v.some((x) => x === null)) throw new Error(`tracker reading of nest ${name}: X, Y and Z must be numbers`);
        return { point_name: name, value: v as [number, number, number], units: n.trackerUnit as LengthUnit };
      });
      await api.postTrackerNests(id, { readings });
      await refresh();
      setAnyway(false);
      setSaved('Nests and tracker readings saved.');
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setSaving(false);
    }
  };

  const status = stepStatus(state, 2);
  const serverHasReadings = (detail?.object.tracker_nests.length ?? 0) > 0;
  return (
    <div>
      <Card title="Nests in the reference plate" testid="nests-card">
        <div className="row" style={{ alignItems: 'center', marginBottom: '0.5rem' }}>
          <Segmented
            label="Source of the nest centres"
            value={n.mode}
            testid="nest-mode"
            disabled={ro}
            options={[{ value: 'certificate', label: 'Certificate values' }, { value: 'stereo', label: 'Stereo measurement' }]}
            onChange={(m) => dispatch({ type: 'setNestMode', mode: m })}
          />
          <NestNamesField names={n.names} disabled={ro} onCommit={(names) => dispatch({ type: 'setNestNames', names })} />
        </div>
        {n.mode === 'certificate' ? <CertificateForm /> : <StereoForm />}
      </Card>

      <TrackerCard />

      <ResidualCard tol={tol} />

      {!ro && (
        <Card title="Save">
          <MissingList items={status.missing} testid="nests-missing" />
          {error && <Msg kind="error" testid="nests-error">{error}</Msg>}
          {error && asksForRevision(error) && state.sessionId && <RevisionAction sessionId={state.sessionId} step={2} />}
          {sync.state === 'stored' && saved && <Msg kind="ok" testid="nests-saved">{saved} The service holds the values shown.</Msg>}
          {sync.state === 'edited' && serverHasReadings && (
            <Msg kind="warn" testid="nests-not-stored">
              Edited here, not stored: {sync.differs.join('; ')} differ{sync.differs.length === 1 ? 's' : ''} from what the service holds. Save to store them; until then the run uses the stored values.
            </Msg>
          )}
          {warnings.length > 0 && status.done && (
            <label className="check" data-testid="nests-anyway">
              <input type="checkbox" checked={anyway} data-testid="nests-save-anyway" onChange={(e) => setAnyway(e.target.checked)} />
              Save despite: {warnings.join(' ')}
            </label>
          )}
          <div className="row" style={{ alignItems: 'center' }}>
            <button type="button" className="btn primary" data-testid="save-nests" disabled={saving || !status.done || (warnings.length > 0 && !anyway)} onClick={save}>
              {saving ? 'Saving…' : 'Save nests and readings'}
            </button>
            <SyncBadge state={sync.state} testid="nests-sync" />
          </div>
        </Card>
      )}
    </div>
  );
}

/** Nest names are committed when the field loses focus (or on Enter), so commas can be typed. */
function NestNamesField(props: { names: string[]; disabled?: boolean; onCommit: (names: string[]) => void }) {
  const [text, setText] = useState(props.names.join(', '));
  const joined = props.names.join(', ');
  useEffect(() => setText(joined), [joined]);
  const commit = () => props.onCommit(text.split(/[,;\s]+/).map((x) => x.trim()).filter(Boolean));
  return (
    <label className="field">
      <span className="lbl">Nest names (comma separated)</span>
      <input
        type="text"
        value={text}
        data-testid="nest-names"
        disabled={props.disabled}
        onChange={(e) => setText(e.target.value)}
        onBlur={commit}
        onKeyDown={(e) => { if (e.key === 'Enter') commit(); }}
      />
    </label>
  );
}

function CertificateForm() {
  const { state, dispatch } = useWizard();
  const n = state.nests;
  return (
    <div>
      <p className="hint">Reflector centres in the reference plate's frame (origin at the board's top-left outer corner, x right, y down, z into the board), from the plate's certificate.</p>
      <LengthUnitSelect label="Unit of the certificate values" value={n.certificateUnit} testid="cert-unit" disabled={state.readOnly} onChange={(u) => dispatch({ type: 'setCertificateUnit', unit: u })} onConvert={(from, to) => dispatch({ type: 'convertUnit', target: 'certificate', from, to })} />
      <div className="grid">
        {n.names.map((name) => (
          <Vec3Field key={name} label={`Nest ${name} in ${state.setup.chainOrder[0]}`} value={n.certificate[name] ?? ['', '', '']} testid={`cert-${name}`} disabled={state.readOnly} onChange={(v) => dispatch({ type: 'setCertificate', nest: name, value: v })} />
        ))}
      </div>
    </div>
  );
}

function StereoForm() {
  const { state, dispatch, refresh, onStale } = useWizard();
  const n = state.nests;
  const [active, setActive] = useState<string>(n.names[0] ?? 'r');
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const cam = state.setup.cameras.find((c) => c.key === n.stereo.camera);
  return (
    <div>
      <p className="hint">
        Two or more images in which {state.setup.chainOrder[0]} and the nests are visible. Tap each nest's centre in every image; the service triangulates them in {state.setup.chainOrder[0]} and moves each by the reflector offset along the plate normal (reflector centre = triangulated point − offset · z, z into the board: a positive offset puts the centre in front of the board).
      </p>
      <div className="row">
        <TextField label="Reflector offset [mm]" numeric value={n.stereo.reflectorOffset} testid="stereo-offset" disabled={state.readOnly} onChange={(v) => dispatch({ type: 'setStereoOffset', value: v })} />
        {!state.readOnly && (
          <FileButton
            label={busy ? 'Uploading…' : 'Add stereo images'}
            accept={IMAGE_ACCEPT}
            multiple
            testid="stereo-file"
            disabled={busy}
            onFiles={async (files) => {
              setError(null);
              setBusy(true);
              try {
                for (const f of files) {
                  const img = await api.uploadImage(f);
                  dispatch({ type: 'addStereoImage', image: { imageId: String(img.id), fileName: f.name, width: img.width, height: img.height } });
                }
              } catch (e) {
                setError(messageOf(e));
              } finally {
                setBusy(false);
              }
            }}
          />
        )}
      </div>
      {error && <Msg kind="error" testid="stereo-error">{error}</Msg>}
      <Segmented label="Nest to tap" value={active} testid="stereo-active" options={n.names.map((x) => ({ value: x, label: `Nest ${x}` }))} onChange={setActive} />
      {n.stereo.images.map((img, k) => (
        <div key={img.image.imageId} className="fieldset" data-testid={`stereo-image-${k}`}>
          <div className="row" style={{ alignItems: 'center' }}>
            <strong>{img.image.fileName}</strong>
            <span className="hint">{n.names.map((x) => `${x}: ${img.taps[x] ? '✓' : '—'}`).join('  ')}</span>
            <span className="spacer" />
            {img.image.itemId ? <span className="badge ok">stored</span> : <span className="badge none">not stored yet</span>}
            {!state.readOnly && (
              <button
                type="button"
                className="btn small danger"
                data-testid={`stereo-image-${k}-remove`}
                onClick={async () => {
                  setError(null);
                  try {
                    if (img.image.itemId) await api.deleteStereoImage(state.sessionId!, { index: img.image.itemIndex ?? k, id: img.image.itemId });
                    dispatch({ type: 'removeStereoImage', imageId: img.image.imageId });
                    if (img.image.itemId) await refresh();
                  } catch (e) {
                    if (await onStale(e, `remove the stereo image ${img.image.fileName}`)) return;
                    setError(messageOf(e));
                  }
                }}
              >
                Remove
              </button>
            )}
          </div>
          <PointPicker
            imageId={img.image.imageId}
            width={img.image.width ?? Number(cam?.width ?? 1600)}
            height={img.image.height ?? Number(cam?.height ?? 1200)}
            value={img.taps[active] ?? null}
            label={`Nest ${active} in ${img.image.fileName}`}
            testid={`stereo-${k}-picker`}
            disabled={state.readOnly || !!img.image.itemId}
            markers={n.names.filter((x) => x !== active && img.taps[x]).map((x, i) => ({ point: img.taps[x]!, label: x, colour: PLATE_COLOURS[i % PLATE_COLOURS.length] }))}
            onChange={(p) => dispatch({ type: 'setStereoTap', imageId: img.image.imageId, nest: active, point: p })}
          />
        </div>
      ))}
    </div>
  );
}

function TrackerCard() {
  const { state, dispatch, detail, refresh, onStale } = useWizard();
  const stored = new Set((detail?.object.tracker_nests ?? []).map((r) => r.point_name));
  const [removeError, setRemoveError] = useState<string | null>(null);
  const n = state.nests;
  const ro = state.readOnly;
  const [text, setText] = useState('');
  const [fileName, setFileName] = useState<string | null>(null);
  const [parsed, setParsed] = useState<ParseResult | null>(null);
  const [importUnit, setImportUnit] = useState<LengthUnit | ''>('');
  const mapping = useMemo(() => (parsed ? matchNames(n.names, parsed.points.map((p) => p.name)) : null), [parsed, n.names]);
  const [overrides, setOverrides] = useState<Record<string, string>>({});
  const chosen = (name: string) => overrides[name] ?? mapping?.[name] ?? '';
  const unitDisagrees = parsed?.detectedUnit && importUnit && parsed.detectedUnit !== importUnit;

  const doParse = (t: string, name: string | null) => {
    setText(t);
    setFileName(name);
    setParsed(t.trim() ? parsePointExport(t) : null);
    setOverrides({});
  };

  const [importNote, setImportNote] = useState<string | null>(null);
  const apply = () => {
    if (!parsed || !importUnit) return;
    // Readings share one unit: imported values are converted into the unit already chosen for the
    // typed ones (or that unit becomes the file's when none was chosen yet).
    const target: LengthUnit = n.trackerUnit || importUnit;
    const values: Record<string, Vec3Text> = {};
    for (const name of n.names) {
      const p = parsed.points.find((x) => x.name === chosen(name));
      if (p) values[name] = p.xyz.map((v) => String(target === importUnit ? v : convertLength(v, importUnit, target))) as Vec3Text;
    }
    dispatch({ type: 'setTrackerAll', values, unit: target });
    setImportNote(`Imported ${Object.keys(values).join(', ')}${fileName ? ` from ${fileName}` : ''}${target !== importUnit ? `, converted from ${importUnit} to ${target}` : ''}.`);
    setParsed(null);
    setText('');
    setFileName(null);
  };

  return (
    <Card title="Tracker readings of the nests (TCS)" testid="tracker-card">
      <div className="row">
        <LengthUnitSelect label="Unit of the readings" value={n.trackerUnit} allowEmpty testid="tracker-unit" disabled={ro} onChange={(u) => dispatch({ type: 'setTrackerUnit', unit: u })} onConvert={(from, to) => dispatch({ type: 'convertUnit', target: 'tracker', from, to })} />
      </div>
      <div className="wide-vec">
        {n.names.map((name) => (
          <Vec3Field key={name} label={`Reflector in nest ${name}`} value={n.tracker[name] ?? ['', '', '']} testid={`tracker-${name}`} disabled={ro} onChange={(v) => dispatch({ type: 'setTracker', nest: name, value: v })} />
        ))}
      </div>
      {!ro && n.names.some((x) => stored.has(x)) && (
        <div className="row" data-testid="tracker-stored">
          {n.names.filter((x) => stored.has(x)).map((x) => (
            <button
              key={x}
              type="button"
              className="btn small danger"
              data-testid={`tracker-${x}-remove`}
              onClick={async () => {
                setRemoveError(null);
                try {
                  const newest = [...(detail?.object.tracker_nests ?? [])].reverse().find((r) => r.point_name === x);
                  await api.deleteTrackerNest(state.sessionId!, x, newest?.id);
                  await refresh();
                } catch (e) {
                  if (await onStale(e, `remove the stored reading of nest ${x}`)) return;
                  setRemoveError(messageOf(e));
                }
              }}
            >
              Remove the stored reading of nest {x}
            </button>
          ))}
        </div>
      )}
      {removeError && <Msg kind="error" testid="tracker-remove-error">{removeError}</Msg>}
      {importNote && <Msg kind="ok" testid="import-note">{importNote}</Msg>}
      {!ro && (
        <details className="fieldset" data-testid="tracker-import" open={!!parsed}>
          <summary style={{ minHeight: 44, display: 'flex', alignItems: 'center', cursor: 'pointer', fontWeight: 600 }}>Import or paste a SpatialAnalyzer export (CSV / TXT)</summary>
          <div className="row" style={{ margin: '0.5rem 0' }}>
            <FileButton label="Choose CSV / TXT file" accept=".csv,.txt,text/csv,text/plain" testid="tracker-file" onFiles={async ([f]) => doParse(await f.text(), f.name)} />
            <LengthUnitSelect label="Unit of the file" value={importUnit} allowEmpty testid="import-unit" onChange={setImportUnit} />
          </div>
          <label className="field">
            <span className="lbl">…or paste lines like “Collection, Group, Point name, X, Y, Z” or “r 1012.5 -233.2 10.0”</span>
            <textarea value={text} data-testid="tracker-paste" onChange={(e) => doParse(e.target.value, null)} />
          </label>
          {parsed && (
            <div data-testid="import-preview">
              <p className="hint">
                {fileName ? `${fileName}: ` : ''}{parsed.points.length} points, {parsed.delimiter} separated{parsed.hasHeader ? ', with header' : ''}.
                {parsed.detectedUnit && ` The file mentions ${parsed.detectedUnit}.`}
              </p>
              {parsed.errors.map((e, i) => <Msg key={i} kind="warn">{e.line ? `line ${e.line}: ` : ''}{e.message}</Msg>)}
              {unitDisagrees && <Msg kind="warn" testid="import-unit-warning">The file says {parsed.detectedUnit}, but you chose {importUnit}: check the unit.</Msg>}
              <div className="table-wrap">
                <table className="data">
                  <thead><tr><th>Nest</th><th>Point in the file</th><th>X</th><th>Y</th><th>Z</th></tr></thead>
                  <tbody>
                    {n.names.map((name) => {
                      const p = parsed.points.find((x) => x.name === chosen(name));
                      return (
                        <tr key={name}>
                          <td>{name}</td>
                          <td>
                            <select aria-label={`Point for nest ${name}`} value={chosen(name)} data-testid={`import-map-${name}`} onChange={(e) => setOverrides({ ...overrides, [name]: e.target.value })}>
                              <option value="">—</option>
                              {parsed.points.map((x) => <option key={x.line} value={x.name}>{[x.collection, x.group, x.name].filter(Boolean).join(' / ')}</option>)}
                            </select>
                          </td>
                          <td>{p ? p.xyz[0] : '—'}</td><td>{p ? p.xyz[1] : '—'}</td><td>{p ? p.xyz[2] : '—'}</td>
                        </tr>
                      );
                    })}
                  </tbody>
                </table>
              </div>
              {!importUnit && <p className="hint" style={{ color: 'var(--bad)' }}>Choose the unit of the file to import.</p>}
              <button type="button" className="btn primary" data-testid="import-apply" disabled={!importUnit || !n.names.some((x) => chosen(x))} onClick={apply}>
                Use these readings
              </button>
            </div>
          )}
        </details>
      )}
    </Card>
  );
}
