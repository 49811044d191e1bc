/** Heading alignment: reflector readings with the IMU heading while the robot turns on the spot
 * (three or more). The service fits a circle and estimates the yaw offset between the IMU heading
 * and the TCS; poses may then give the IMU heading instead of the TCS yaw. */
import { useState } from 'react';
import { messageOf } from '../api/client';
import { api } from '../api/service';
import { fmt, parseNumber, type LengthUnit } from '../lib/units';
import { useWizard } from '../state/context';
import { tryVec3 } from '../state/convert';
import type { Vec3Text } from '../state/wizard';
import { Card, LengthUnitSelect, Msg, TextField, Vec3Field } from './ui';

export function HeadingCard() {
  const { state, detail, refresh } = useWizard();
  const readings = detail?.heading_readings ?? [];
  const [v, setV] = useState<Vec3Text>(['', '', '']);
  const [unit, setUnit] = useState<LengthUnit>('mm');
  const [imu, setImu] = useState('');
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const usesImu = state.captures.some((c) => c.pose.kind === 'reflector_yaw' && c.pose.imu)
    || state.evaluation.shots.some((s) => s.pose.kind === 'reflector_yaw' && s.pose.imu);
  const ha = (state.result as { heading_alignment?: { offset_deg?: number; rms_deg?: number; radius_mm?: number } | null } | null)?.heading_alignment;
  if (!usesImu && !readings.length) return null;
  const add = async () => {
    setError(null);
    setBusy(true);
    try {
      const yaw = parseNumber(imu);
      const p = tryVec3(v, unit);
      if (!p || yaw === null) throw new Error('give the reflector reading and the IMU heading');
      await api.addHeadingReading(state.sessionId!, { point_name: `heading ${readings.length + 1}`, reflector_tcs: v.map((t) => parseNumber(t)!) as [number, number, number], units: unit, imu_yaw_deg: yaw });
      setV(['', '', '']);
      setImu('');
      await refresh();
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  };
  return (
    <Card title="Heading alignment (IMU)" testid="heading-card">
      <p className="hint">Turn the robot on the spot; at three or more headings record the tracker reading of its reflector and the IMU heading.</p>
      {readings.length > 0 && (
        <div className="table-wrap">
          <table className="data" data-testid="heading-table">
            <thead><tr><th>#</th><th>x [mm]</th><th>y [mm]</th><th>z [mm]</th><th>IMU heading [°]</th></tr></thead>
            <tbody>
              {readings.map((r, i) => (
                <tr key={r.id}><td>{i + 1}</td><td>{fmt(r.value_mm[0], 2)}</td><td>{fmt(r.value_mm[1], 2)}</td><td>{fmt(r.value_mm[2], 2)}</td><td>{fmt(r.imu_yaw_deg, 3)}</td></tr>
              ))}
            </tbody>
          </table>
        </div>
      )}
      {ha && <Msg kind="info" testid="heading-result">IMU → TCS yaw offset {fmt(ha.offset_deg, 3)}°, RMS {fmt(ha.rms_deg, 3)}°, turning radius {fmt(ha.radius_mm, 1)} mm.</Msg>}
      {readings.length < 3 && <Msg kind="warn">{3 - readings.length} more reading(s) needed.</Msg>}
      {!state.readOnly && (
        <div className="grid">
          <Vec3Field label="Robot reflector in TCS" value={v} testid="heading-reflector" onChange={setV} />
          <div className="row">
            <LengthUnitSelect value={unit} testid="heading-unit" onChange={setUnit} />
            <TextField label="IMU heading [°]" numeric value={imu} testid="heading-imu" onChange={setImu} />
            <button type="button" className="btn primary" data-testid="heading-add" disabled={busy} onClick={add}>Add reading</button>
          </div>
        </div>
      )}
      {error && <Msg kind="error" testid="heading-error">{error}</Msg>}
    </Card>
  );
}
