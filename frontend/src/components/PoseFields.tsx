/** The robot pose of a capture or shot: the tracker reading of the robot's reflector and its heading
 * (zero roll and pitch, levelled tracker), or the whole H_tcs_rcs. */
import { useState } from 'react';
import { messageOf } from '../api/client';
import { api } from '../api/service';
import { convertText, convertVec, type PoseDraft } from '../state/wizard';
import { AngleUnitSelect, FileButton, LengthUnitSelect, Msg, Segmented, TextField, Vec3Field } from './ui';

export function PoseFields(props: { value: PoseDraft; onChange: (p: PoseDraft) => void; testid: string; disabled?: boolean }) {
  const p = props.value;
  const [importMsg, setImportMsg] = useState<{ kind: 'ok' | 'error'; text: string } | null>(null);
  return (
    <div data-testid={props.testid}>
      <Segmented
        label="Kind of robot pose"
        value={p.kind}
        testid={`${props.testid}-kind`}
        disabled={props.disabled}
        options={[
          { value: 'reflector_yaw', label: 'Reflector + heading' },
          { value: 'matrix', label: 'Full pose H_tcs_rcs' },
        ]}
        onChange={(k) => {
          if (k === p.kind) return;
          props.onChange(k === 'matrix' ? { kind: 'matrix', matrix: '', unit: p.unit } : { kind: 'reflector_yaw', reflector: ['', '', ''], unit: p.unit, yaw: '', angleUnit: 'deg' });
        }}
      />
      {p.kind === 'reflector_yaw' ? (
        <div className="grid" style={{ marginTop: '0.5rem' }}>
          <Vec3Field label="Robot reflector in TCS" value={p.reflector} testid={`${props.testid}-reflector`} disabled={props.disabled} onChange={(v) => props.onChange({ ...p, reflector: v })} />
          <div className="row">
            <LengthUnitSelect value={p.unit} testid={`${props.testid}-unit`} disabled={props.disabled} onChange={(u) => props.onChange({ ...p, unit: u })}
              onConvert={(from, to) => props.onChange({ ...p, unit: to, reflector: convertVec(p.reflector, from, to) })} />
            <TextField label={p.imu ? 'IMU heading' : 'Heading (yaw of RCS x about TCS z)'} numeric value={p.yaw} testid={`${props.testid}-yaw`} disabled={props.disabled} onChange={(v) => props.onChange({ ...p, yaw: v })} />
            <AngleUnitSelect value={p.angleUnit} testid={`${props.testid}-angle-unit`} disabled={props.disabled} onChange={(u) => props.onChange({ ...p, angleUnit: u })}
              onConvert={(from, to) => props.onChange({ ...p, angleUnit: to, yaw: convertText(p.yaw, from, to) })} />
            <label className="check">
              <input type="checkbox" checked={!!p.imu} data-testid={`${props.testid}-imu`} disabled={props.disabled} onChange={(e) => props.onChange({ ...p, imu: e.target.checked })} />
              The heading is the IMU's (aligned by the heading readings)
            </label>
          </div>
        </div>
      ) : (
        <div className="grid" style={{ marginTop: '0.5rem' }}>
          <label className="field">
            <span className="lbl">H_tcs_rcs (4 rows of 4, or 3 rows; rotation unitless, translation in the unit chosen)</span>
            <textarea value={p.matrix} data-testid={`${props.testid}-matrix`} disabled={props.disabled} onChange={(e) => props.onChange({ ...p, matrix: e.target.value })} />
          </label>
          <div className="row">
            <LengthUnitSelect label="Unit of the translation" value={p.unit} testid={`${props.testid}-unit`} disabled={props.disabled} onChange={(u) => props.onChange({ ...p, unit: u })} />
            {!props.disabled && (
              <FileButton
                label="Import HALCON pose"
                accept=".dat,.txt"
                testid={`${props.testid}-halcon`}
                onFiles={async ([f]) => {
                  setImportMsg(null);
                  try {
                    const r = await api.importHalconPose(f);
                    props.onChange({ kind: 'matrix', matrix: r.H.map((row) => row.join(' ')).join('\n'), unit: 'mm' });
                    setImportMsg({ kind: 'ok', text: `Read ${r.file} (translation in mm).` });
                  } catch (e) {
                    setImportMsg({ kind: 'error', text: messageOf(e) });
                  }
                }}
              />
            )}
          </div>
          {importMsg && <Msg kind={importMsg.kind}>{importMsg.text}</Msg>}
        </div>
      )}
    </div>
  );
}
