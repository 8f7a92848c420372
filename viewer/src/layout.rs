//! The viewer's layout, sent with every recording as its blueprint: the world as it
//! stands beside the world with its recent trails (a visible time range on the trail
//! points, see [`crate::logger`]), the time series and the events; the time panel on
//! `sim_time`, the timeline the trails' range is on. With trails of 0 s the world view
//! takes the whole top row.
//!
//! ```text
//! ┌─────────────── world ────────────────┬──────────────── trails ───────────────┐
//! │ bodies, headings, map, lidar, stalls  │ map, and the trail points of the last │
//! │ (the latest of each)                  │ `--trail` seconds                     │
//! ├── velocities and steering ──┬── odometry drift (m, rad) ──┬──── events ─────┤
//! │ plots/**                    │ odometry/**                 │ events          │
//! └─────────────────────────────┴─────────────────────────────┴─────────────────┘
//! ```

use rerun::blueprint::components::{
    ColumnShare, ContainerKind, IncludedContent, QueryExpression, RootContainer, RowShare,
    ViewClass, VisibleTimeRange,
};
use rerun::external::re_log_types::{
    ApplicationId, BlueprintActivationCommand, LogMsg, RecordingId,
};
use rerun::external::re_sdk_types::blueprint::archetypes as bp;
use rerun::RecordingStream;

/// The timeline the trails view's range is on (the logger's sim time).
pub const TIMELINE: &str = "sim_time";

/// Ids of the layout's views and containers: fixed, as each recording's blueprint is a
/// store of its own.
const WORLD: [u8; 16] = id(1);
const TRAILS: [u8; 16] = id(2);
const MOTION: [u8; 16] = id(3);
const DRIFT: [u8; 16] = id(4);
const EVENTS: [u8; 16] = id(5);
const TOP: [u8; 16] = id(6);
const BOTTOM: [u8; 16] = id(7);
const ROOT: [u8; 16] = id(8);

/// A version-4 UUID whose last byte is `n`.
const fn id(n: u8) -> [u8; 16] {
    [
        0x66, 0x6c, 0x65, 0x65, 0x74, 0x73, 0x40, 0x6d, 0x80, 0, 0, 0, 0, 0, 0, n,
    ]
}

/// `view/<uuid>` or `container/<uuid>`.
fn path(kind: &str, id: &[u8; 16]) -> String {
    let hex: String = id.iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{kind}/{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// The visible time range of the trails view: the last `seconds` of sim time up to the
/// time cursor.
pub fn trail_range(seconds: f64) -> rerun::datatypes::VisibleTimeRange {
    use rerun::datatypes::{TimeInt, TimeRange, TimeRangeBoundary};
    let ns = (seconds.max(0.0) * 1e9).min(i64::MAX as f64) as i64;
    rerun::datatypes::VisibleTimeRange {
        timeline: TIMELINE.into(),
        range: TimeRange {
            start: TimeRangeBoundary::CursorRelative(TimeInt(-ns)),
            end: TimeRangeBoundary::CursorRelative(TimeInt(0)),
        },
    }
}

/// The layout's blueprint messages for application `app`, trails of `trail` seconds.
pub fn messages(app: ApplicationId, trail: f64) -> anyhow::Result<Vec<LogMsg>> {
    let (rec, storage) = rerun::RecordingStreamBuilder::new(app)
        .recording_id(RecordingId::random())
        .blueprint()
        .memory()?;
    rec.set_time_sequence("blueprint", 0);
    let view = |id: &[u8; 16], class: &str, name: &str, origin: &str, query: &[&str]| {
        let at = path("view", id);
        rec.log(
            at.as_str(),
            &bp::ViewBlueprint::new(ViewClass(class.into()))
                .with_display_name(name)
                .with_space_origin(origin),
        )?;
        rec.log(
            format!("{at}/ViewContents"),
            &bp::ViewContents::new(query.iter().map(|q| QueryExpression((*q).into()))),
        )
    };
    view(
        &WORLD,
        "2D",
        "world",
        "/world",
        &["+ $origin/**", "- $origin/trails/**"],
    )?;
    let trails = trail > 0.0;
    if trails {
        view(
            &TRAILS,
            "2D",
            "trails",
            "/world",
            &["+ $origin/map/**", "+ $origin/trails/**"],
        )?;
        rec.log(
            format!("{}/VisibleTimeRanges", path("view", &TRAILS)),
            &bp::VisibleTimeRanges::new([VisibleTimeRange(trail_range(trail))]),
        )?;
    }
    view(
        &MOTION,
        "TimeSeries",
        "velocities and steering",
        "/plots",
        &["+ $origin/**"],
    )?;
    view(
        &DRIFT,
        "TimeSeries",
        "odometry drift (m, rad)",
        "/odometry",
        &["+ $origin/**"],
    )?;
    view(&EVENTS, "TextLog", "events", "/events", &["+ $origin/**"])?;
    let container = |id: &[u8; 16], kind, parts: &[String], shares: &[f32]| {
        let mut c = bp::ContainerBlueprint::new(kind)
            .with_contents(parts.iter().map(|p| IncludedContent(p.as_str().into())));
        c = match kind {
            ContainerKind::Vertical => c.with_row_shares(shares.iter().map(|&v| RowShare::from(v))),
            _ => c.with_col_shares(shares.iter().map(|&v| ColumnShare::from(v))),
        };
        rec.log(path("container", id).as_str(), &c)
    };
    let views =
        |ids: &[&[u8; 16]]| -> Vec<String> { ids.iter().map(|i| path("view", i)).collect() };
    let (top, shares): (&[&[u8; 16]], &[f32]) = if trails {
        (&[&WORLD, &TRAILS], &[1.0, 1.0])
    } else {
        (&[&WORLD], &[1.0])
    };
    container(&TOP, ContainerKind::Horizontal, &views(top), shares)?;
    container(
        &BOTTOM,
        ContainerKind::Horizontal,
        &views(&[&MOTION, &DRIFT, &EVENTS]),
        &[1.0, 1.0, 1.0],
    )?;
    container(
        &ROOT,
        ContainerKind::Vertical,
        &[path("container", &TOP), path("container", &BOTTOM)],
        &[3.0, 1.5],
    )?;
    rec.log(
        "viewport",
        &bp::ViewportBlueprint::new()
            .with_root_container(RootContainer(rerun::datatypes::Uuid { bytes: ROOT }))
            .with_auto_layout(false)
            .with_auto_views(false),
    )?;
    // The trails' range is on sim time: a panel on `tick` would show no trail.
    rec.log(
        "time_panel",
        &bp::TimePanelBlueprint::new().with_timeline(TIMELINE),
    )?;
    rec.flush_blocking()?;
    Ok(storage.take())
}

/// Send the layout with `rec`, active at once.
pub fn send(rec: &RecordingStream, trail: f64) -> anyhow::Result<()> {
    let app = rec
        .store_info()
        .map_or_else(|| "fleetsim".into(), |i| i.application_id().clone());
    let msgs = messages(app, trail)?;
    let Some(blueprint_id) = msgs.first().map(|m| m.store_id().clone()) else {
        anyhow::bail!("the layout's blueprint holds no message");
    };
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_canonical_uuids() {
        let p = path("view", &TRAILS);
        assert_eq!(p, "view/666c6565-7473-406d-8000-000000000002");
    }

    #[test]
    fn the_trails_range_ends_at_the_cursor_and_reaches_back_the_trail() {
        use rerun::datatypes::{TimeInt, TimeRangeBoundary};
        let r = trail_range(2.5);
        assert_eq!(r.timeline.as_str(), TIMELINE);
        assert_eq!(
            r.range.start,
            TimeRangeBoundary::CursorRelative(TimeInt(-2_500_000_000))
        );
        assert_eq!(r.range.end, TimeRangeBoundary::CursorRelative(TimeInt(0)));
    }

    /// The entity paths the blueprint of `trail` seconds logs to.
    fn paths(trail: f64) -> Vec<String> {
        let msgs = messages("fleetsim".into(), trail).expect("blueprint");
        let mut paths = Vec::new();
        for m in &msgs {
            if let LogMsg::ArrowMsg(_, arrow) = m {
                let chunk = rerun::log::Chunk::from_arrow_msg(arrow).expect("a chunk");
                paths.push(chunk.entity_path().to_string());
            }
        }
        paths
    }

    #[test]
    fn the_blueprint_lays_out_every_view_and_the_trails_range() {
        let paths = paths(10.0);
        for want in [
            format!("/{}", path("view", &WORLD)),
            format!("/{}/ViewContents", path("view", &WORLD)),
            format!("/{}", path("view", &TRAILS)),
            format!("/{}/ViewContents", path("view", &TRAILS)),
            format!("/{}/VisibleTimeRanges", path("view", &TRAILS)),
            format!("/{}", path("view", &MOTION)),
            format!("/{}", path("view", &DRIFT)),
            format!("/{}", path("view", &EVENTS)),
            format!("/{}", path("container", &TOP)),
            format!("/{}", path("container", &BOTTOM)),
            format!("/{}", path("container", &ROOT)),
            "/viewport".to_string(),
            "/time_panel".to_string(),
        ] {
            assert!(paths.contains(&want), "{want} missing from {paths:?}");
        }
    }

    #[test]
    fn trails_of_no_seconds_leave_the_trails_view_out() {
        let paths = paths(0.0);
        let trails = format!("/{}", path("view", &TRAILS));
        assert!(paths.iter().all(|p| !p.starts_with(&trails)), "{paths:?}");
        assert!(paths.contains(&format!("/{}", path("view", &WORLD))));
        assert!(paths.contains(&format!("/{}", path("container", &TOP))));
    }
}
